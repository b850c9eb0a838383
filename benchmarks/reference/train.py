"""``python -m benchmarks.reference.train``: the reference pipeline's training loop, one environment step at a
time, printing JSON lines.

    python -m benchmarks.reference.train [--config configs/quick.yaml] [--set section.field=value ...]
        [--max-wall-s S] [--device cpu|cuda] [--env-device cpu|cuda] [--steps N] [--no-eval] [--log-every N]

One ``NavEnv`` instance of the config's arena (``reset`` and ``step`` each ``jax.jit``-ted, called once per
environment step from Python; the observation goes to NumPy and then to torch), the NumPy dual pool and the
torch DARC learner. The schedule is darcjax.train's on the same config:

- warm-up: ceil(train.warmup_transitions / env.num_envs) * env.num_envs uniform random actions (what
  darcjax's warm-up stores), then the first re-partition;
- an iteration is env.num_envs environment steps (darcjax steps that many environments at once); after each,
  the pools re-partition every pools.repartition_every iterations and the learner makes
  train.updates_per_iteration cross updates, each on two minibatches of agent.batch_size;
- greedy evaluation every train.eval_every trained steps and at the end: the torch weights copied into a
  darcjax agent state, scored by darcjax's evaluator (train.eval_episodes tasks on train.eval_arena, in
  rounds of train.eval_envs) on the tasks darcjax.train draws at the same environment step;
- the run ends after darcjax's number of trained steps (whole chunks of train.chunk_iterations
  iterations), after ``--steps N`` trained steps, or at ``--max-wall-s``.

Each line has ``env_steps`` (warm-up included, as darcjax's metrics.csv), ``trained_steps``, ``wall_s``
(seconds since training began, after set-up, compilation and warm-up, evaluations included, as
darcjax.train's wall_s), ``eval_s`` (the evaluations' share), ``env_steps_per_s`` and ``updates_per_s``
(over training time less evaluations), training-episode figures since the previous line, the learner's
means since the previous line and, where one ran, the evaluation's figures (``eval_success_rate`` ...).
The last line (``"final": true``) has the first evaluation at 50% and 90% greedy success (env steps and
wall_s; null if never) and where the time went (``seconds``: act, env, pool, learn, eval).

``--device`` is torch's; ``--env-device`` is JAX's (the environment and the evaluator; default cpu, where
the paper's code runs its simulator). ``--torch-threads`` sets torch's intra-op threads (default torch's
own, the core count); the module sets ``OMP_WAIT_POLICY=PASSIVE`` unless the environment sets it.
"""

from __future__ import annotations

import os

# JAX and torch may share one GPU: JAX takes memory as it needs it instead of most of the card at start.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# torch's OpenMP threads otherwise spin between parallel regions, taking the cores from JAX's env step in the
# same process and, on a shared machine, from each other (measured here: a cross update 10x slower).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from benchmarks.reference.bridge import agent_state  # noqa: E402
from benchmarks.reference.darc import Darc, unsupported  # noqa: E402
from benchmarks.reference.pools import FIELDS, DualPool  # noqa: E402
from darcjax import cli, demonstrations  # noqa: E402
from darcjax import config as cfglib  # noqa: E402
from darcjax.config import Config, ConfigError  # noqa: E402
from darcjax.evaluation import summarize  # noqa: E402
from darcjax.train import _eval_key, evaluate_agent  # noqa: E402
from darcjax.trainer import make_trainer, num_chunks  # noqa: E402

THRESHOLDS = (0.5, 0.9)
"""Greedy success levels the final line reports the first evaluation at."""
EVAL_FIELDS = ("success_rate", "collision_rate", "timeout_rate", "mean_path_length_m", "spl", "mean_return")
LEARN_FIELDS = ("critic_loss", "actor_loss", "q_value", "critic_disagreement")


def jax_device(name: str) -> jax.Device:
    """The first JAX device of platform ``cpu`` or ``cuda``."""
    return jax.devices("cpu" if name == "cpu" else "gpu")[0]


@contextmanager
def on_device(name: str) -> Any:
    """Run JAX computations (env, evaluator, darcjax's loop) on the named device."""
    with jax.default_device(jax_device(name)):
        yield


def versions() -> dict[str, str]:
    return {"jax": jax.__version__, "torch": torch.__version__, "mujoco": mujoco.__version__}


def trained_steps_of(config: Config) -> int:
    """Trained env steps of darcjax.train's run of ``config`` (whole chunks, warm-up excluded)."""
    return num_chunks(config) * config.train.chunk_iterations * config.env.num_envs


def _json(x: Any) -> Any:
    """Floats that JSON can hold (NaN and inf become null)."""
    if isinstance(x, dict):
        return {k: _json(v) for k, v in x.items()}
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    return x


def run(
    config: Config,
    device: str = "cpu",
    env_device: str = "cpu",
    max_wall_s: float | None = None,
    steps: int | None = None,
    evaluate: bool = True,
    log_every: int | None = None,
    emit: Callable[[dict], None] | None = None,
    torch_threads: int | None = None,
) -> dict:
    """Train the reference pipeline on ``config``; each JSON row goes to ``emit``; returns the final row.

    ``steps``: trained env steps (default: darcjax.train's run of the config). ``log_every``: trained steps
    between rows (default one darcjax chunk, train.chunk_iterations * env.num_envs). ``evaluate`` False skips
    every evaluation (throughput alone). ``torch_threads``: torch's intra-op threads (None: torch's default).
    """
    emit = emit or (lambda row: None)
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    with on_device(env_device):
        return _run(config, device, env_device, max_wall_s, steps, evaluate, log_every, emit)


def _run(
    config: Config,
    device: str,
    env_device: str,
    max_wall_s: float | None,
    steps: int | None,
    evaluate: bool,
    log_every: int | None,
    emit: Callable[[dict], None],
) -> dict:
    ec, ac, pc, tc = config.env, config.agent, config.pools, config.train
    t_setup = time.perf_counter()
    demos = None
    if pc.demonstrations:
        t = demonstrations.load_for_config(pc.demonstrations, config, lambda m: None)
        demos = {k: np.asarray(getattr(t, k)) for k in FIELDS}
    tr = make_trainer(config)  # darcjax's env and evaluator (its agent is only the evaluator's acting rule)
    env = tr.env
    obs_size, action_size = env.observation_size, env.action_size
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    seed = tc.seed
    rng = np.random.default_rng(seed)
    key = jax.random.PRNGKey(seed)
    darc = Darc(ac, obs_size, action_size, device=device, seed=seed)
    pool = DualPool(pc, obs_size, action_size, demos)
    n_envs, batch = ec.num_envs, ac.batch_size
    total = steps if steps is not None else trained_steps_of(config)
    log_every = log_every or tc.chunk_iterations * n_envs

    state = reset(key)
    jax.block_until_ready(step(state, jnp.zeros(action_size, jnp.float32)))
    evaluate_fn = None
    if evaluate:
        probe = jax.tree.map(lambda x: x[None], agent_state(darc, targets=False))
        evaluate_fn = (
            jax.jit(jax.vmap(tr.evaluate, in_axes=(0, 0, None)))
            .lower(probe, _eval_key(seed, 0, 1), np.int32(0))
            .compile()
        )
    compile_s = time.perf_counter() - t_setup

    def env_step(state: Any, action: np.ndarray) -> tuple[Any, tuple]:
        nxt = step(state, action)
        m = nxt.metrics
        host = jax.device_get(
            (nxt.obs, nxt.final_obs, nxt.reward, nxt.terminated, nxt.truncated)
            + (m.finished, m.success, m.collision, m.episode_return)
        )
        return nxt, host

    def store(obs: np.ndarray, action: np.ndarray, host: tuple) -> np.ndarray:
        """Pool the transition from ``obs``; returns the observation to act on next."""
        new_obs, final_obs, reward, terminated, truncated = host[:5]
        pool.add(
            {
                "obs": obs,
                "action": action,
                "reward": reward,
                "next_obs": final_obs,
                "terminal": terminated,
                "truncated": truncated,
            }
        )
        return new_obs

    # Warm-up: as many random transitions as darcjax's warm-up stores, then the first re-partition.
    t0 = time.perf_counter()
    obs = np.asarray(state.obs)
    warm_steps = tr.warmup_iterations * n_envs
    for _ in range(warm_steps):
        action = rng.uniform(-1.0, 1.0, action_size).astype(np.float32)
        state, host = env_step(state, action)
        obs = store(obs, action, host)
    pool.repartition()
    warmup_s = time.perf_counter() - t0

    secs = dict.fromkeys(("act", "env", "pool", "learn", "eval"), 0.0)
    learn_sums = dict.fromkeys(LEARN_FIELDS, 0.0)
    learn_count = 0
    episodes = {"episodes": 0, "successes": 0, "collisions": 0, "return_sum": 0.0}
    trained = iteration = updates = 0
    last_eval = 0
    reached: dict[float, dict | None] = dict.fromkeys(THRESHOLDS, None)
    best: dict | None = None
    last_summary: dict | None = None
    rows = 0
    stopped = "steps"
    train_start = time.perf_counter()

    def evaluate_now() -> dict:
        t = time.perf_counter()
        st = jax.tree.map(lambda x: x[None], agent_state(darc, targets=False))
        env_steps = warm_steps + trained
        out = evaluate_agent(tr, evaluate_fn, st, _eval_key(seed, env_steps, 1), tc.eval_episodes)
        summary = summarize(out)
        secs["eval"] += time.perf_counter() - t
        return summary

    def row(summary: dict | None) -> dict:
        nonlocal learn_sums, learn_count, episodes
        wall = time.perf_counter() - train_start
        busy = max(wall - secs["eval"], 1e-9)
        eps = episodes["episodes"]
        r: dict[str, Any] = {
            "pipeline": "reference",
            "env_steps": warm_steps + trained,
            "trained_steps": trained,
            "wall_s": round(wall, 3),
            "eval_s": round(secs["eval"], 3),
            "env_steps_per_s": trained / busy,
            "updates": updates,
            "updates_per_s": updates / busy,
            "episodes": eps,
            "success_rate": episodes["successes"] / eps if eps else float("nan"),
            "collision_rate": episodes["collisions"] / eps if eps else float("nan"),
            "episode_return": episodes["return_sum"] / eps if eps else float("nan"),
            **{k: (v / learn_count if learn_count else float("nan")) for k, v in learn_sums.items()},
            "excellent_fraction": pool.excellent.size / max(pool.ordinary.size, 1),
            "threshold": float(pool.threshold),
        }
        if summary is not None:
            r.update({f"eval_{k}": summary[k] for k in EVAL_FIELDS})
            r["eval_episodes"] = summary["episodes"]
        learn_sums = dict.fromkeys(LEARN_FIELDS, 0.0)
        learn_count = 0
        episodes = {"episodes": 0, "successes": 0, "collisions": 0, "return_sum": 0.0}
        return r

    def record_eval(summary: dict, r: dict) -> None:
        nonlocal best, last_summary
        last_summary = summary
        at = {"env_steps": r["env_steps"], "trained_steps": trained, "wall_s": r["wall_s"]}
        if best is None or summary["success_rate"] > best["success_rate"]:
            best = {"success_rate": summary["success_rate"], **at}
        for thr in THRESHOLDS:
            if reached[thr] is None and summary["success_rate"] >= thr:
                reached[thr] = {"success_rate": summary["success_rate"], **at}

    while trained < total:
        t = time.perf_counter()
        action = darc.act(obs[None], rng)[0]
        t_act = time.perf_counter()
        state, host = env_step(state, action)
        t_env = time.perf_counter()
        obs = store(obs, action, host)
        secs["act"] += t_act - t
        secs["env"] += t_env - t_act
        finished, success, collision, ep_return = host[5:]
        if finished:
            episodes["episodes"] += 1
            episodes["successes"] += int(success)
            episodes["collisions"] += int(collision)
            episodes["return_sum"] += float(ep_return)
        trained += 1
        t = time.perf_counter()
        if trained % n_envs == 0:  # the end of one darcjax iteration: re-partition, then learn
            if iteration % pc.repartition_every == 0:
                pool.repartition()
            t_pool = time.perf_counter()
            secs["pool"] += t_pool - t
            for _ in range(tc.updates_per_iteration):
                mbs = (darc.to_tensors(pool.sample(rng, batch)), darc.to_tensors(pool.sample(rng, batch)))
                metrics = darc.update(mbs)
                for k in LEARN_FIELDS:
                    learn_sums[k] += metrics[k]  # tensors: read once per row, not once per update
                learn_count += 1
                updates += 1
            iteration += 1
            secs["learn"] += time.perf_counter() - t_pool
        else:
            secs["pool"] += time.perf_counter() - t
        over_wall = max_wall_s is not None and time.perf_counter() - train_start >= max_wall_s
        eval_due = evaluate and tc.eval_every and trained - last_eval >= tc.eval_every
        last = trained >= total or over_wall
        if eval_due or (last and evaluate and last_eval != trained) or trained % log_every == 0 or last:
            learn_sums = {k: float(v) for k, v in learn_sums.items()}
            summary = None
            if eval_due or (last and evaluate and last_eval != trained):
                summary = evaluate_now()
                last_eval = trained
            r = row(summary)
            if summary is not None:
                record_eval(summary, r)
            emit(_json(r))
            rows += 1
        if over_wall and trained < total:
            stopped = "wall"
            break

    wall = time.perf_counter() - train_start
    busy = max(wall - secs["eval"], 1e-9)
    final = {
        "final": True,
        "pipeline": "reference",
        "stopped": stopped,
        "env_steps": warm_steps + trained,
        "trained_steps": trained,
        "updates": updates,
        "wall_s": round(wall, 3),
        "env_steps_per_s": trained / busy,
        "updates_per_s": updates / busy,
        "compile_s": round(compile_s, 3),
        "warmup_s": round(warmup_s, 3),
        "warmup_steps": warm_steps,
        "seconds": {k: round(v, 3) for k, v in secs.items()},
        "time_to_50": reached[0.5],
        "time_to_90": reached[0.9],
        "best_eval": best,
        "final_eval_success_rate": last_summary["success_rate"] if last_summary else None,
        "arena": ec.arena,
        "eval_arena": tc.eval_arena or ec.arena,
        "num_envs": n_envs,
        "updates_per_iteration": tc.updates_per_iteration,
        "batch_size": batch,
        "device": str(darc.device),
        "env_device": env_device,
        "torch_threads": torch.get_num_threads(),
        **versions(),
    }
    return _json(final)


def parse_args(argv: list[str] | None) -> tuple[Config, Any]:
    p = cli.Parser(prog="python -m benchmarks.reference.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", help="darcjax YAML config (default: the shipped quick.yaml)")
    cli.add_overrides(p)
    p.add_argument("--max-wall-s", type=float, help="stop after this much training wall time (s)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="torch's device (default cpu)")
    p.add_argument(
        "--env-device", choices=("cpu", "cuda"), default="cpu", help="JAX's device for the env and evaluator"
    )
    p.add_argument("--steps", type=int, help="trained env steps (default: darcjax.train's run of the config)")
    p.add_argument("--no-eval", action="store_true", help="no evaluation (throughput alone)")
    p.add_argument(
        "--log-every", type=int, help="trained env steps between lines (default one darcjax chunk)"
    )
    p.add_argument(
        "--torch-threads", type=int, help="torch intra-op threads (default: torch's, the core count)"
    )
    a = p.parse_args(argv)
    path = Path(a.config) if a.config else cfglib.builtin_config_path("quick")
    try:
        cfg = cfglib.load(path, a.set)
    except ConfigError as e:
        p.error(str(e))
    if cfg.agent.algo != "darc":
        p.error(f"the reference pipeline implements DARC only (agent.algo is {cfg.agent.algo!r})")
    if off := unsupported(cfg.agent):  # Darc refuses them too, for callers of run()
        p.error(f"the reference pipeline implements the paper's DARC, without {', '.join(off)}")
    if a.device == "cuda" and not torch.cuda.is_available():
        p.error("--device cuda: torch finds no CUDA device")
    if a.env_device == "cuda" and not any(d.platform == "gpu" for d in jax.devices()):
        p.error("--env-device cuda: JAX finds no GPU")
    for name in ("steps", "log_every", "torch_threads"):
        if getattr(a, name) is not None and getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    if a.max_wall_s is not None and a.max_wall_s <= 0:
        p.error("--max-wall-s must be positive")
    return cfg, a


def main(argv: list[str] | None = None) -> int:
    cfg, a = parse_args(argv)

    def emit(row: dict) -> None:
        print(json.dumps(row), flush=True)

    final = run(
        cfg, a.device, a.env_device, a.max_wall_s, a.steps, not a.no_eval, a.log_every, emit, a.torch_threads
    )
    emit(final)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
