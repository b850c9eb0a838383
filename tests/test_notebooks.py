"""The notebooks are stored without outputs, start with a papermill parameters cell, and run top to bottom
with small parameters (papermill, the ``python3`` kernel of this interpreter: jupyter_client starts
``python -m ipykernel_launcher`` as ``sys.executable``, so no kernel needs installing)."""

import ast
import json
import re
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest
from _tiny import TINY

from darcjax.config import apply_overrides

ROOT = Path(__file__).parent.parent
NOTEBOOKS = ROOT / "notebooks"
NAMES = ("01_quickstart", "02_ablation", "03_environment")


# The quickstart trains quick.yaml at the sizes of the suite's tiny run (tests/_tiny.py), so its training and
# evaluation programs are the ones the session fixture ``tiny_finished`` compiled: read from the compilation
# cache, not compiled again. Its checkpoints are the notebook's own choice (not part of any program).
QUICKSTART_SIZES = apply_overrides(
    {},
    [
        o
        for o in TINY
        if not o.startswith(("train.checkpoint_every", "train.keep_checkpoints", "train.total_"))
    ],
)
# The ablation notebook's arms (2 vmapped seeds, other configs) compile programs of their own.
SIZES = {
    "env": {"num_envs": 8, "max_steps": 60},
    "agent": {"actor_hidden": [16, 16], "critic_hidden": [16, 16], "batch_size": 16},
    "pools": {"ordinary_capacity": 4000, "excellent_capacity": 3000},  # the 2000 demonstrations fit
    "train": {
        "warmup_transitions": 64,
        "updates_per_iteration": 1,
        "chunk_iterations": 10,
        "eval_every": 80,
        "eval_envs": 8,
        "eval_episodes": 8,
        "checkpoint_every": 0,
    },
}
SMALL = {
    "01_quickstart": {
        "TOTAL_ENV_STEPS": 80,
        "OVERRIDES": QUICKSTART_SIZES,
        "RANDOM_STEPS": 3,
        "EVAL_EPISODES": 4,
        "SIM_EPISODES": 2,
        "SIM_MAX_STEPS": 20,
    },
    "02_ablation": {
        "ARMS": ["darc", "peemef_darc"],
        "SWEEP_BASE": "peemef_darc",
        "MIX_RATIOS": [0.7],  # the peemef_darc arm itself: reused, not trained again
        "QUANTILES": [0.1],  # likewise
        "SEEDS": 2,
        "TOTAL_ENV_STEPS": 160,
        "EVALS": 2,
        "THRESHOLD": 0.0,
        "DEMO_TRANSITIONS": 100,
        "OVERRIDES": SIZES,
    },
    "03_environment": {
        "RANDOM_LAYOUTS": 3,
        "RANDOM_ACTIONS": 200,
        "THROUGHPUT_ARENA": "open",
        "BATCH_SIZES": [1, 4],
        "THROUGHPUT_STEPS": 3,
    },
}
TRAINING = ("01_quickstart", "02_ablation")


def _path(name):
    return NOTEBOOKS / f"{name}.ipynb"


def _parameter_names(nb):
    code = [c for c in nb.cells if c.cell_type == "code"]
    tree = ast.parse(code[0].source)
    return code[0], {t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets}


@pytest.mark.parametrize("name", NAMES)
def test_stored_without_outputs_with_a_parameters_cell_first(name):
    nb = nbformat.read(_path(name), as_version=4)
    nbformat.validate(nb)
    assert nb.metadata.kernelspec.name == "python3"
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, cell.source[:80]
    first, names = _parameter_names(nb)
    assert first.metadata.get("tags") == ["parameters"]
    assert set(SMALL[name]) <= names, "the test sets parameters the notebook does not have"
    if name in TRAINING:
        assert "RUN_ROOT" in names


def _outputs(nb):
    """(text of all stream and text outputs, Markdown outputs, number of PNG images, error outputs)."""
    text, markdown, images, errors = [], [], 0, []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            if out.output_type == "stream":
                text.append(out.text)
            elif out.output_type == "error":
                errors.append(f"{out.ename}: {out.evalue}")
            else:
                data = out.get("data", {})
                images += "image/png" in data
                markdown += [data["text/markdown"]] if "text/markdown" in data else []
    return "".join(text), markdown, images, errors


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """name -> (executed notebook, its RUN_ROOT), each run once with its SMALL parameters."""
    import papermill
    from jupyter_client.kernelspec import KernelSpecManager

    argv = KernelSpecManager().get_kernel_spec("python3").argv
    assert argv[0] in ("python", "python3", sys.executable), (
        f"kernel python3 runs {argv[0]}, not this interpreter"
    )
    done = {}

    def execute(name):
        if name not in done:
            tmp = tmp_path_factory.mktemp(name)
            params = {**SMALL[name], **({"RUN_ROOT": str(tmp / "runs")} if name in TRAINING else {})}
            out = tmp / f"{name}.ipynb"
            papermill.execute_notebook(
                str(_path(name)),
                str(out),
                parameters=params,
                kernel_name="python3",
                cwd=str(tmp),
                progress_bar=False,
            )
            done[name] = (nbformat.read(out, as_version=4), tmp / "runs")
        return done[name]

    return execute


def test_quickstart_trains_evaluates_exports_and_the_torch_policy_matches(executed, tiny_finished):
    # tiny_finished first: its programs, compiled in this process, are the cache's for the notebook's kernel.
    nb, runs = executed("01_quickstart")
    text, _, images, errors = _outputs(nb)
    assert not errors
    assert images == 4  # the state; the state and its observation; the curves; the trajectories
    obs = re.search(r"observation: \[([^\]]*)\]", text).group(1).split()
    assert len(obs) == 28
    v, w, jv, jw = map(
        float,
        re.search(
            r"torch runtime: v = (\S+) m/s, w = (\S+) rad/s; JAX agent: v = (\S+), w = (\S+)", text
        ).groups(),
    )
    assert abs(v - jv) < 1e-3 and abs(w - jw) < 1e-3
    sim = ast.literal_eval(re.search(r"(\{'episodes': 2.*\})", text).group(1))
    assert sim["outcome_agreement"] == 1.0
    rows = (runs / "run" / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("env_steps,seed") and len(rows) == 1 + 4  # four chunks of 20 steps, one seed
    assert json.loads((runs / "run" / "eval.json").read_text())["final"]["episodes"] == 4
    assert (runs / "export" / "policy.json").is_file()


def test_ablation_arms_and_sweeps_with_a_threshold_table(executed):
    nb, runs = executed("02_ablation")
    text, markdown, images, errors = _outputs(nb)
    assert not errors and images == 2
    assert sorted(p.name for p in runs.iterdir() if (p / "metrics.csv").exists()) == [
        "darc",
        "peemef_darc",
    ]  # M=0.7 and P=0.1 are the peemef_darc arm itself: not trained again
    # the demonstration arm on the open room trains on the planner's open-room recording
    demos = json.loads(str(np.load(runs / "demos-open.npz")["metadata"]))
    assert demos["arenas"] == ["open"] and demos["transitions"] == 100
    peemef = (runs / "peemef_darc" / "config.yaml").read_text()
    assert "demos-open.npz" in peemef
    for arm in ("darc", "peemef_darc"):
        seeds = {line.split(",")[1] for line in (runs / arm / "metrics.csv").read_text().splitlines()[1:]}
        assert seeds == {"0", "1"}
    (table,) = markdown
    lines = table.splitlines()
    assert [ln.split("|")[1].strip() for ln in lines[2:]] == [
        "darc",
        "peemef_darc",
        "M=0.7",
        "P=0.1",
    ]
    assert "not reached" not in table  # THRESHOLD 0: every run reaches it at its first evaluation
    # the first evaluation: 64 warm-up steps and one chunk of 10 iterations of 8 envs
    assert all(ln.split("|")[2].strip() == "144" for ln in lines[2:])


def test_environment_draws_everything_and_times_each_batch_size(executed):
    nb, _ = executed("03_environment")
    text, _, images, errors = _outputs(nb)
    assert not errors and images == 6
    rates = re.findall(r"^\s*(\d+) envs:\s+([\d,]+) env steps/s", text, re.M)
    assert [int(n) for n, _ in rates] == [1, 4] and all(float(r.replace(",", "")) > 0 for _, r in rates)
