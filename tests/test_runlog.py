"""The TensorBoard side of :class:`darcjax.runlog.RunLog`: the scalars land in an event file (read back here
with a TFRecord reader of our own and tensorboardX's Event proto), and opening the writer loads no torch."""

import json
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent


def read_scalars(tb_dir: Path) -> list[tuple[int, str, float]]:
    """(step, tag, value) of every scalar in the event files under ``tb_dir``, in file order. A TFRecord is
    a little-endian uint64 length, a uint32 CRC of it, the payload and a uint32 CRC of the payload."""
    from tensorboardX.proto import event_pb2

    out = []
    for path in sorted(tb_dir.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        i = 0
        while i < len(data):
            (n,) = struct.unpack_from("<Q", data, i)
            event = event_pb2.Event.FromString(data[i + 12 : i + 12 + n])
            i += 12 + n + 4
            out += [(event.step, v.tag, v.simple_value) for v in event.summary.value]
    return out


CHILD = textwrap.dedent(
    """
    import json, sys
    from darcjax.runlog import RunLog
    log = RunLog(sys.argv[1])
    log.write([{"env_steps": 40, "seed": 0, "success_rate": 0.25}, {"env_steps": 40, "seed": 1, "success_rate": 0.5}])
    log.write([{"env_steps": 80, "seed": 0, "success_rate": 0.75, "critic_loss": float("nan")}])
    log.close()
    loaded = "torch" in sys.modules
    try:
        import torch  # noqa: F401  (still importable afterwards)
        importable = True
    except ImportError:
        importable = False
    print(json.dumps({"torch_loaded": loaded, "torch_importable": importable}))
    """
)


def test_scalars_are_written_per_seed_and_no_torch_is_loaded_for_them(tmp_path):
    pytest.importorskip("torch")  # with torch installed, tensorboardX would import it
    p = subprocess.run(
        [sys.executable, "-c", CHILD, str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert p.returncode == 0, p.stderr[-2000:]
    got = json.loads(p.stdout.strip().splitlines()[-1])
    assert got == {"torch_loaded": False, "torch_importable": True}
    # NaN (a missing value) is left out, as metrics.csv leaves its cell empty
    assert read_scalars(tmp_path / "tb") == [
        (40, "seed0/success_rate", 0.25),
        (40, "seed1/success_rate", 0.5),
        (80, "seed0/success_rate", 0.75),
    ]


def test_with_torch_already_loaded_the_writer_leaves_it_be(tmp_path):
    torch = pytest.importorskip("torch")
    from darcjax.runlog import RunLog

    log = RunLog(tmp_path)
    log.write([{"env_steps": 8, "seed": 0, "wall_s": 1.5}])
    log.close()
    assert sys.modules["torch"] is torch
    assert read_scalars(tmp_path / "tb") == [(8, "seed0/wall_s", 1.5)]
