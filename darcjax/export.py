"""``python -m darcjax.export``: a trained run -> safetensors weights, ``policy.json`` and optionally ONNX.

    python -m darcjax.export --run runs/NAME [--checkpoint best|last|STEP] [--seed I] --out exported/NAME
                             [--onnx] [--actor 1|2] [--force]

The export is the algorithm's acting rule without noise: DARC's two actors and two critics (take a_1 if
Q_1(s, a_1) >= Q_2(s, a_2) else a_2), DA-DDPG's two actors and its critic, the actor alone for TD3 and DDPG.
``--actor K`` exports actor K alone (no critics). The runtime is :mod:`darcjax.deploy` (torch only); the
format is described in :mod:`darcjax.deploy.spec`.

:func:`sim_to_sim` drives the simulator with the exported torch policy one environment at a time and
compares its outcomes with darcjax.evaluation's JAX rollout on the same tasks (``benchmarks/sim_to_sim.py``).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from darcjax import __version__, cli, compile_cache, xla_flags
from darcjax.config import AgentConfig, Config, ConfigError
from darcjax.deploy import spec as speclib
from darcjax.deploy.spec import (
    ActionSpec,
    ExportError,
    LimitsSpec,
    NetworkSpec,
    ObservationSpec,
    PolicySpec,
)

ONNX_OPSET = 17
PPO_NOT_EXPORTED = (
    "agent.algo ppo is not exported: the runtime runs darcjax's deterministic tanh actors, and a Brax PPO "
    "policy (running observation statistics, a Gaussian head) has no such layout yet; evaluate it with "
    "python -m darcjax.evaluate"
)


# --- flax params <-> runtime tensors ---------------------------------------------------------------------


def _dense_layers(params: Any) -> list[tuple[str, Any]]:
    """[(runtime layer name, flax Dense params)] in order: hidden.0, hidden.1, ..., out."""
    p = params["params"]
    hidden = sorted((k for k in p if k.startswith("hidden_")), key=lambda k: int(k.split("_")[1]))
    return [(f"hidden.{k.split('_')[1]}", p[k]) for k in hidden] + [("out", p["out"])]


def to_tensors(prefix: str, params: Any) -> dict[str, np.ndarray]:
    """One flax network's params -> ``{prefix.hidden.k.weight: (out, in), ...}`` float32 (torch layout)."""
    out = {}
    for name, dense in _dense_layers(params):
        out[f"{prefix}.{name}.weight"] = np.ascontiguousarray(np.asarray(dense["kernel"], np.float32).T)
        out[f"{prefix}.{name}.bias"] = np.asarray(dense["bias"], np.float32)
    return out


def from_tensors(prefix: str, tensors: dict[str, np.ndarray]) -> dict:
    """Inverse of :func:`to_tensors`: a flax ``{"params": {"hidden_k": {kernel, bias}, "out": ...}}``."""
    names = {k[len(prefix) + 1 :].rsplit(".", 1)[0] for k in tensors if k.startswith(prefix + ".")}
    params = {}
    for n in names:
        flax_name = "out" if n == "out" else "hidden_" + n.split(".")[1]
        params[flax_name] = {
            "kernel": jnp.asarray(np.asarray(tensors[f"{prefix}.{n}.weight"]).T),
            "bias": jnp.asarray(np.asarray(tensors[f"{prefix}.{n}.bias"])),
        }
    return {"params": params}


def policy_tensors(
    agent_state: Any, algo: str, actor: int | None = None
) -> tuple[dict[str, np.ndarray], NetworkSpec]:
    """The runtime tensors of one seed's agent state and the acting-rule part of the network spec.

    ``actor`` (1-based) keeps that actor alone. The sizes in the returned spec other than counts and judges
    are filled in by :func:`build_spec`.
    """
    actors = list(agent_state.actors)
    if actor is not None:
        if not 1 <= actor <= len(actors):
            raise ValueError(f"--actor {actor}: {algo} has {len(actors)} actor(s)")
        actors, critics, judges = [actors[actor - 1]], [], ()
    elif len(actors) == 1:
        critics, judges = [], ()  # TD3 and DDPG act with the actor alone
    else:
        from darcjax.algo import make_agent

        judges = make_agent(AgentConfig(algo=algo), 1, 1).judges  # the acting rule's critic per actor
        used = sorted(set(judges))
        critics = [agent_state.critics[j] for j in used]
        judges = tuple(used.index(j) for j in judges)
    tensors = {}
    for i, p in enumerate(actors):
        tensors.update(to_tensors(f"actors.{i}", p))
    for i, p in enumerate(critics):
        tensors.update(to_tensors(f"critics.{i}", p))
    net = NetworkSpec(28, 2, "relu", (), (), len(actors), len(critics), judges)
    return tensors, net


# --- the spec ---------------------------------------------------------------------------------------------


def build_spec(
    cfg: Config, net: NetworkSpec, source: dict[str, Any], obs_size: int, action_size: int
) -> PolicySpec:
    """The :class:`PolicySpec` of ``cfg``'s networks, observation, action mapping and robot (no files yet)."""
    from darcjax.env import lidar
    from darcjax.env import robot as robot_lib

    ec, ac = cfg.env, cfg.agent
    robot = robot_lib.profile(ec.robot)
    network = dataclasses.replace(
        net,
        obs_size=obs_size,
        action_size=action_size,
        activation=ac.activation,
        actor_hidden=tuple(ac.actor_hidden),
        critic_hidden=tuple(ac.critic_hidden),
    )
    return PolicySpec(
        algorithm=ac.algo,
        network=network,
        observation=ObservationSpec(
            beams=ec.lidar_beams,
            fov=ec.lidar_fov,
            beam_angles=tuple(float(a) for a in lidar.beam_angles(ec.lidar_beams, ec.lidar_fov)),
            min_range=ec.lidar_min_range,
            max_range=ec.lidar_max_range,
            range_scale=ec.lidar_max_range,
        ),
        action=ActionSpec(
            v_max=robot.max_linear_velocity,
            w_max=robot_lib.angular_range(robot, ec),
            fixed_linear_velocity=ec.fixed_linear_velocity,
        ),
        limits=LimitsSpec(
            wheel_radius=robot.wheel_radius,
            wheel_separation=robot.wheel_separation,
            max_wheel_speed=robot.max_wheel_speed,
            linear_acceleration=ec.linear_acceleration,
            angular_acceleration=ec.angular_acceleration,
            control_dt=ec.control_dt,
        ),
        robot={**dataclasses.asdict(robot), "max_wheel_speed": robot.max_wheel_speed},
        darcjax_version=__version__,
        source=source,
        files={},
        training={"env": cfg.env.model_dump(mode="json"), "reward": cfg.reward.model_dump(mode="json")},
    )


# --- writing ----------------------------------------------------------------------------------------------


def write_onnx(module: Any, path: Path, obs_size: int) -> None:
    """torch.onnx.export of the runtime module: obs (N, obs_size) -> action, command, actor.

    The TorchScript-based exporter (``dynamo=False``): the dynamo one needs onnxscript, not a dependency.
    """
    import torch

    from darcjax.deploy.policy import ONNX_INPUT, ONNX_OUTPUTS

    batch = {0: "batch"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(
            module,
            (torch.zeros(2, obs_size),),
            str(path),
            dynamo=False,
            opset_version=ONNX_OPSET,
            input_names=[ONNX_INPUT],
            output_names=list(ONNX_OUTPUTS),
            dynamic_axes={name: batch for name in (ONNX_INPUT, *ONNX_OUTPUTS)},
        )


def _new_file_mode() -> int:
    """The mode ``open()`` gives a new file under the process's umask (0o644 under the usual 022)."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def export_agent(
    agent_state: Any,
    cfg: Config,
    out_dir: str | Path,
    *,
    actor: int | None = None,
    onnx: bool = False,
    source: dict[str, Any] | None = None,
    force: bool = False,
) -> PolicySpec:
    """Write one seed's agent (no seed axis) as an export folder; returns its spec.

    Files are written first and ``policy.json`` last (through a rename), so an interrupted export has no
    ``policy.json`` and the runtime refuses it.
    """
    from safetensors.numpy import save_file

    from darcjax.deploy.policy import build_module, load_weights
    from darcjax.env.navigation import observation_size

    out = Path(out_dir)
    if (out / speclib.SPEC_FILE).exists() and not force:
        raise FileExistsError(f"{out} already holds an export; pass --force to replace it")
    tensors, net = policy_tensors(agent_state, cfg.agent.algo, actor)
    bad = sorted(k for k, v in tensors.items() if not np.isfinite(v).all())
    if bad:  # a policy that cannot act: refused before a file is touched
        raise ExportError(f"the agent's {', '.join(bad[:4])} hold NaN or infinite values; nothing exported")
    out.mkdir(parents=True, exist_ok=True)
    for name in (speclib.SPEC_FILE, speclib.WEIGHTS_FILE, speclib.ONNX_FILE):
        (out / name).unlink(missing_ok=True)
    src = {"actor": actor, **(source or {})}
    spec = build_spec(cfg, net, src, obs_size=observation_size(cfg.env), action_size=2)
    if spec.network.tensor_shapes() != {k: v.shape for k, v in tensors.items()}:
        raise ExportError("agent parameters do not match the config's network sizes")  # a bug, not user error
    save_file(tensors, str(out / speclib.WEIGHTS_FILE), metadata={"format": speclib.FORMAT})
    # safetensors writes through a private temporary file (mode 0600); give it the mode its neighbours get.
    os.chmod(out / speclib.WEIGHTS_FILE, _new_file_mode())
    files = {speclib.WEIGHTS_FILE: speclib.sha256(out / speclib.WEIGHTS_FILE)}
    spec = dataclasses.replace(spec, files=files)
    if onnx:
        module = build_module(spec, load_weights(out, spec))
        write_onnx(module, out / speclib.ONNX_FILE, spec.network.obs_size)
        files[speclib.ONNX_FILE] = speclib.sha256(out / speclib.ONNX_FILE)
        spec = dataclasses.replace(spec, files=files, onnx={"opset": ONNX_OPSET, "exporter": "torchscript"})
    tmp = out / (speclib.SPEC_FILE + ".tmp")
    tmp.write_text(spec.to_json())
    os.replace(tmp, out / speclib.SPEC_FILE)
    return spec


def export_run(
    run_dir: str | Path,
    out_dir: str | Path,
    checkpoint: str = "best",
    seed: int = 0,
    actor: int | None = None,
    onnx: bool = False,
    force: bool = False,
) -> PolicySpec:
    """Export seed ``seed`` of a run's ``best`` / ``last`` / env-step checkpoint; see :func:`export_agent`."""
    from darcjax.run_folder import load_checkpoint

    run_dir = Path(run_dir)
    cfg, seeds, state, env_steps, loaded = load_checkpoint(run_dir, checkpoint)
    if not 0 <= seed < seeds:
        raise ValueError(f"--seed {seed}: the run has {seeds} seed(s)")
    one = jax.tree.map(lambda x: np.asarray(x[seed]), state)
    source = {"run": str(run_dir.absolute()), "checkpoint": loaded, "env_steps": env_steps, "seed": seed}
    return export_agent(one, cfg, out_dir, actor=actor, onnx=onnx, source=source, force=force)


# --- the JAX acting rule of an export, and the sim-to-sim check --------------------------------------------


def jax_policy(folder: str | Path) -> tuple[PolicySpec, Any, Any]:
    """(spec, agent-like object with ``act``, state) running an export's weights through darcjax.algo's
    acting rule (``common.make_act``), for comparisons with the torch runtime."""
    from darcjax.algo import common
    from darcjax.deploy.policy import load_weights

    folder = Path(folder)
    spec = speclib.read_spec(folder)
    weights = {k: v.numpy() for k, v in load_weights(folder, spec).items()}
    n = spec.network
    cfg = AgentConfig(
        algo=spec.algorithm,
        actor_hidden=n.actor_hidden,
        critic_hidden=n.critic_hidden,
        activation=n.activation,
    )
    nets = common.Networks.build(cfg, n.obs_size, n.action_size)
    state = common.AgentState(
        actors=tuple(from_tensors(f"actors.{i}", weights) for i in range(n.actors)),
        critics=tuple(from_tensors(f"critics.{i}", weights) for i in range(n.critics)),
        target_actors=(),
        target_critics=(),
        actor_opt=(),
        critic_opt=(),
        step=jnp.zeros((), jnp.int32),
    )
    act = common.make_act(nets, cfg, n.judges if n.actors > 1 else (0,))
    return spec, SimpleNamespace(act=act), state


def sim_env(spec: PolicySpec, arena: str | None = None, **overrides: Any) -> Any:
    """The export's simulator with evaluation settings (no lidar noise, jitter or randomisation, as
    :func:`darcjax.trainer.evaluation_env_fields`) on ``arena``; ``overrides`` are EnvConfig fields on top."""
    from darcjax import config as cfglib
    from darcjax import env as envlib
    from darcjax.evaluation import evaluation_env_fields

    cfg = cfglib.from_dict(spec.training, source="from policy.json")
    arena = arena or cfg.env.arena
    return envlib.make(arena, cfg.env, cfg.reward, **{**evaluation_env_fields(), **overrides})


def torch_rollout(policy: Any, env: Any, keys: jax.Array) -> dict[str, np.ndarray]:
    """One episode per reset key (E,) with the torch runtime: the env jitted for one instance, the policy
    on numpy observations, one step at a time. Returns per-episode success, collision, timeout, length,
    episode_return (E,)."""
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    fields = ("success", "collision", "timeout", "length", "episode_return")
    rec: dict[str, list] = {f: [] for f in fields}
    for key in keys:
        state = reset(key)
        for _ in range(env.config.max_steps):
            action = policy.infer(np.asarray(state.obs)[None])[0][0]
            state = step(state, jnp.asarray(action))
            m = state.metrics
            if bool(m.finished):
                break
        for f, v in zip(
            fields, (m.success, m.collision, m.timeout, m.episode_length, m.episode_return), strict=True
        ):
            rec[f].append(np.asarray(v))
    return {f: np.array(v) for f, v in rec.items()}


def sim_to_sim(
    export_dir: str | Path, arena: str | None = None, episodes: int = 20, seed: int = 0, **env_overrides: Any
) -> dict[str, Any]:
    """Success rates of the torch runtime (one env at a time) and the JAX rollout (darcjax.evaluation,
    vmapped) on the same ``episodes`` tasks, and how often their outcomes agree.

    Both start from the same reset keys (as :func:`darcjax.evaluation.make_rollout` draws them from
    ``PRNGKey(seed)``); the JAX side runs the export's weights through darcjax.algo's acting rule.
    """
    from darcjax.deploy import load_policy
    from darcjax.evaluation import make_rollout

    spec, agent, state = jax_policy(export_dir)
    policy = load_policy(export_dir)
    env = sim_env(spec, arena, **env_overrides)
    key = jax.random.PRNGKey(seed)
    jax_out = jax.jit(make_rollout(env, agent, episodes))(state, key)
    reset_keys = jax.random.split(jax.random.split(key)[1], episodes)  # make_rollout's reset keys
    torch_out = torch_rollout(policy, env, reset_keys)
    jx = {
        f: np.asarray(getattr(jax_out, f))
        for f in ("success", "collision", "timeout", "length", "episode_return")
    }
    same = np.ones(episodes, bool)
    for f in ("success", "collision", "timeout", "length"):
        same &= torch_out[f] == jx[f]
    return {
        "torch_success_rate": float(torch_out["success"].mean()),
        "jax_success_rate": float(jx["success"].mean()),
        "episodes": episodes,
        "arena": env.config.arena,
        "outcome_agreement": float(same.mean()),
        "max_return_diff": float(np.max(np.abs(torch_out["episode_return"] - jx["episode_return"]))),
        "torch": {f: v.tolist() for f, v in torch_out.items()},
        "jax": {f: v.tolist() for f, v in jx.items()},
    }


# --- command line -----------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    p = cli.Parser(prog="python -m darcjax.export", description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="run folder written by python -m darcjax.train")
    p.add_argument("--checkpoint", default="best", help="best (default), last, or an env-step number")
    p.add_argument("--seed", type=int, default=0, help="which of the run's seeds (default 0)")
    p.add_argument("--out", required=True, help="export folder to write")
    p.add_argument("--onnx", action="store_true", help="also write policy.onnx")
    p.add_argument("--actor", type=int, choices=(1, 2), help="export this actor alone (no critics)")
    p.add_argument("--force", action="store_true", help="replace an existing export in --out")
    compile_cache.add_option(p)
    a = p.parse_args(argv)
    compile_cache.configure(a)
    xla_flags.apply()
    if a.checkpoint not in ("best", "last") and not a.checkpoint.isdigit():
        p.error(f"--checkpoint must be best, last or an env-step number (got {a.checkpoint!r})")
    if (why := cli.folder_problem(a.out)) is not None:
        p.error(f"--out {why}")
    if (Path(a.run) / "config.yaml").is_file():
        from darcjax import config as cfglib

        try:
            algo = cfglib.load(Path(a.run) / "config.yaml").agent.algo
        except ConfigError as e:
            p.error(str(e))
        if algo == "ppo":
            p.error(PPO_NOT_EXPORTED)
    try:
        spec = export_run(a.run, a.out, a.checkpoint, a.seed, a.actor, a.onnx, a.force)
    except (ConfigError, FileNotFoundError, FileExistsError, ValueError) as e:
        p.error(str(e))
    n = spec.network
    print(
        f"exported {spec.algorithm} ({n.actors} actor(s), {n.critics} critic(s)) from {a.run} at "
        f"{spec.source['env_steps']} env steps to {a.out}: "
        + ", ".join(sorted(spec.files))
        + f", {speclib.SPEC_FILE}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
