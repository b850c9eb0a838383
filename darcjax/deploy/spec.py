"""The export format: ``policy.json`` (everything but the weights), read and checked without jax.

An export folder holds

- ``policy.json``: this module's :class:`PolicySpec` as JSON (format name and version, network sizes, the
  acting rule, the observation layout, the action mapping, the robot's limits, where it came from);
- ``policy.safetensors``: the weights, named as the runtime module's ``state_dict`` (torch layout: a Linear
  weight is (out_features, in_features));
- ``policy.onnx`` (optional): the runtime module exported to ONNX.

``policy.json`` records each file's SHA-256, so a file replaced or partially copied is refused.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "darcjax-policy"
FORMAT_VERSION = 1
SPEC_FILE = "policy.json"
WEIGHTS_FILE = "policy.safetensors"
ONNX_FILE = "policy.onnx"
ACTIVATIONS = ("relu", "tanh", "elu", "gelu", "silu")
EXTRA = ("goal_distance_m", "goal_heading_rad", "linear_velocity_m_s", "angular_velocity_rad_s")
"""The 4 values after the beams, in order: distance to the goal, heading error to the goal (wrapped to
[-pi, pi], positive = goal to the left), the current command v and w."""


class ExportError(ValueError):
    """An export folder that cannot be used: missing, truncated or inconsistent files."""


def beam_angles(beams: int, fov: float) -> np.ndarray:
    """(beams,) float32 rad from the heading, evenly over ``fov`` (the simulator's formula, without jax)."""
    if beams == 1:
        return np.zeros(1, np.float32)
    return (-fov / 2 + np.arange(beams) * fov / (beams - 1)).astype(np.float32)


@dataclass(frozen=True)
class NetworkSpec:
    """Sizes of the exported networks and the acting rule that combines them.

    ``judges[i]`` is the critic that scores actor i's action; the best score wins, ties go to the lower
    index (DARC: (0, 1); DA-DDPG: (0, 0)). One actor: ``judges == ()`` and no critics.
    """

    obs_size: int
    action_size: int
    activation: str
    actor_hidden: tuple[int, ...]
    critic_hidden: tuple[int, ...]
    actors: int
    critics: int
    judges: tuple[int, ...]

    def tensor_shapes(self) -> dict[str, tuple[int, ...]]:
        """Name -> shape of every weight the runtime module expects (its ``state_dict``)."""
        shapes: dict[str, tuple[int, ...]] = {}

        def dense(prefix: str, n_in: int, n_out: int) -> None:
            shapes[f"{prefix}.weight"] = (n_out, n_in)
            shapes[f"{prefix}.bias"] = (n_out,)

        for i in range(self.actors):
            n_in = self.obs_size
            for k, h in enumerate(self.actor_hidden):
                dense(f"actors.{i}.hidden.{k}", n_in, h)
                n_in = h
            dense(f"actors.{i}.out", n_in, self.action_size)
        for i in range(self.critics):
            n_in = self.obs_size
            for k, h in enumerate(self.critic_hidden):
                dense(f"critics.{i}.hidden.{k}", n_in, h)
                # The action joins the state's features after the first layer.
                n_in = h + (self.action_size if k == 0 else 0)
            dense(f"critics.{i}.out", n_in, 1)
        return shapes


@dataclass(frozen=True)
class ObservationSpec:
    """Layout of the observation (obs_size = beams + 4): beam i reads the range at ``beam_angles[i]`` rad
    from the heading (counter-clockwise positive), clipped to [min_range, max_range] m and divided by
    ``range_scale``; then the :data:`EXTRA` values, unscaled."""

    beams: int
    fov: float
    beam_angles: tuple[float, ...]
    min_range: float
    max_range: float
    range_scale: float
    extra: tuple[str, ...] = EXTRA


@dataclass(frozen=True)
class ActionSpec:
    """Raw action a in [-1, 1]^2 -> command: v = (a_0 + 1) / 2 * v_max m/s (or ``fixed_linear_velocity``),
    w = a_1 * w_max rad/s."""

    v_max: float
    w_max: float
    fixed_linear_velocity: float | None


@dataclass(frozen=True)
class LimitsSpec:
    """What the simulator applies after the mapping, every ``control_dt`` s: the wheel envelope
    |v| + |w| L / 2 <= wheel_radius * max_wheel_speed (scaling v and w by one factor), then v and w each
    move at most (linear, angular)_acceleration * control_dt from the previous command, then the command is
    brought back into the envelope within that limit (|v| gives way first, then |w|)."""

    wheel_radius: float
    wheel_separation: float
    max_wheel_speed: float
    """rad/s of each wheel."""
    linear_acceleration: float
    """m/s^2."""
    angular_acceleration: float
    """rad/s^2."""
    control_dt: float
    """s."""


@dataclass(frozen=True)
class PolicySpec:
    """Everything in ``policy.json``. ``files`` maps a file name to its SHA-256 (hex)."""

    algorithm: str
    network: NetworkSpec
    observation: ObservationSpec
    action: ActionSpec
    limits: LimitsSpec
    robot: dict[str, Any]
    darcjax_version: str
    source: dict[str, Any]
    """run (absolute path), checkpoint (best / last / step), env_steps, seed, actor (null: the acting rule)."""
    files: dict[str, str]
    training: dict[str, Any] = field(default_factory=dict)
    """The run's env and reward config sections (to rebuild the simulator for sim-to-sim checks)."""
    onnx: dict[str, Any] = field(default_factory=dict)
    """With ``policy.onnx``: opset and exporter. Input ``obs`` (N, obs_size) float32; outputs ``action``
    (N, 2) raw in [-1, 1], ``command`` (N, 2) (v m/s, w rad/s) of the mapping, ``actor`` (N,) int64."""
    format: str = FORMAT
    format_version: int = FORMAT_VERSION

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = SPEC_FILE) -> PolicySpec:
        """Parse and check ``d``; ExportError naming ``where`` and the problem."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise ExportError(
                f"{where}: not a darcjax policy (format {d.get('format') if isinstance(d, dict) else d!r})"
            )
        if d.get("format_version") != FORMAT_VERSION:
            raise ExportError(
                f"{where}: format_version {d.get('format_version')!r}, this runtime reads {FORMAT_VERSION}; "
                "re-export the run with this darcjax version"
            )
        try:
            net = d["network"]
            spec = cls(
                algorithm=str(d["algorithm"]),
                network=NetworkSpec(
                    obs_size=int(net["obs_size"]),
                    action_size=int(net["action_size"]),
                    activation=str(net["activation"]),
                    actor_hidden=tuple(int(h) for h in net["actor_hidden"]),
                    critic_hidden=tuple(int(h) for h in net["critic_hidden"]),
                    actors=int(net["actors"]),
                    critics=int(net["critics"]),
                    judges=tuple(int(j) for j in net["judges"]),
                ),
                observation=ObservationSpec(
                    **{**d["observation"], "beam_angles": tuple(d["observation"]["beam_angles"])}
                ),
                action=ActionSpec(**d["action"]),
                limits=LimitsSpec(**d["limits"]),
                robot=dict(d["robot"]),
                darcjax_version=str(d["darcjax_version"]),
                source=dict(d["source"]),
                files=dict(d["files"]),
                training=dict(d.get("training", {})),
                onnx=dict(d.get("onnx", {})),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise ExportError(f"{where}: missing or malformed field ({type(e).__name__}: {e})") from None
        spec.check(where)
        return spec

    def check(self, where: str = SPEC_FILE) -> None:
        """Internal consistency; ExportError on the first problem."""
        n, o = self.network, self.observation
        problems = []
        if n.activation not in ACTIVATIONS:
            problems.append(f"activation {n.activation!r} not one of {ACTIVATIONS}")
        if n.actors < 1 or (n.actors > 1 and len(n.judges) != n.actors):
            problems.append(f"{n.actors} actors need one judge each, got judges {list(n.judges)}")
        if any(not 0 <= j < n.critics for j in n.judges):
            problems.append(f"judges {list(n.judges)} name critics outside 0..{n.critics - 1}")
        if n.critics and len(n.critic_hidden) < 2:
            problems.append("critic_hidden needs at least two layers")
        if len(o.beam_angles) != o.beams or n.obs_size != o.beams + len(o.extra):
            problems.append(
                f"obs_size {n.obs_size} != beams {o.beams} ({len(o.beam_angles)} angles) + {len(o.extra)} extra"
            )
        if tuple(o.extra) != EXTRA:
            problems.append(f"observation extra {list(o.extra)}, this runtime builds {list(EXTRA)}")
        if not 0 < o.min_range < o.max_range or not math.isfinite(o.max_range):
            problems.append(f"ranges [{o.min_range}, {o.max_range}] m")
        if n.action_size != 2:
            problems.append(f"action_size {n.action_size}, the (v, w) mapping needs 2")
        if problems:
            raise ExportError(f"{where}: " + "; ".join(problems))


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_spec(folder: str | Path) -> PolicySpec:
    """The checked :class:`PolicySpec` of an export folder; ExportError if missing or invalid."""
    path = Path(folder) / SPEC_FILE
    if not path.is_file():
        raise ExportError(f"{path}: no such file; is {folder} an export folder (python -m darcjax.export)?")
    try:
        d = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ExportError(f"{path}: not valid JSON ({e}); truncated?") from None
    return PolicySpec.from_dict(d, str(path))


def check_file(folder: Path, name: str, spec: PolicySpec) -> Path:
    """``folder / name``, present and with the SHA-256 recorded in ``spec``; ExportError otherwise."""
    path = folder / name
    if name not in spec.files:
        raise ExportError(f"{folder / SPEC_FILE} lists no {name}; export again with it (--onnx for ONNX)")
    if not path.is_file():
        raise ExportError(f"{path}: missing (listed in {SPEC_FILE})")
    if sha256(path) != spec.files[name]:
        raise ExportError(
            f"{path} does not match {SPEC_FILE} (SHA-256 differs): modified, truncated or from another export"
        )
    return path


__all__ = [
    "EXTRA",
    "FORMAT_VERSION",
    "ONNX_FILE",
    "SPEC_FILE",
    "WEIGHTS_FILE",
    "ActionSpec",
    "ExportError",
    "LimitsSpec",
    "NetworkSpec",
    "ObservationSpec",
    "PolicySpec",
    "beam_angles",
    "read_spec",
]
