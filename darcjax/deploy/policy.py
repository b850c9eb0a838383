"""``load_policy``: an export folder -> a torch module (or an onnxruntime session) with ``act(obs) -> (v, w)``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike

from darcjax.deploy import shipped
from darcjax.deploy import spec as speclib
from darcjax.deploy.limits import CommandLimiter
from darcjax.deploy.modules import PolicyModule
from darcjax.deploy.observation import scan_to_observation
from darcjax.deploy.spec import ExportError, PolicySpec

Outputs = tuple[np.ndarray, np.ndarray, np.ndarray]


class _Acting:
    """What both backends offer on top of ``infer``; ``spec`` is the export's :class:`PolicySpec`."""

    spec: PolicySpec

    def infer(self, obs: ArrayLike) -> Outputs:  # pragma: no cover - overridden
        raise NotImplementedError

    def act(self, obs: ArrayLike) -> tuple[float, float] | np.ndarray:
        """The command (v m/s, w rad/s) of the acting rule and the action mapping for obs (obs_size,) ->
        a (v, w) tuple, or (N, obs_size) -> (N, 2) float32. Neither the wheel envelope nor the acceleration
        limit is applied: pass the command through :meth:`limiter` (what the simulator does). ValueError
        for an observation that is not finite; the command is always finite (see :meth:`infer`)."""
        obs = np.asarray(obs, np.float32)
        command = self.infer(obs.reshape(-1, obs.shape[-1]))[1]
        if obs.ndim == 1:
            return float(command[0, 0]), float(command[0, 1])
        return command

    def limiter(self) -> CommandLimiter:
        """A fresh :class:`CommandLimiter` with this export's robot limits, starting from rest."""
        return CommandLimiter(self.spec.limits)

    def observation(
        self,
        ranges: ArrayLike,
        angle_min: float,
        angle_increment: float,
        range_min: float,
        range_max: float,
        goal_xy_robot: ArrayLike,
        v: float,
        w: float,
        zero_is_no_return: bool = True,
    ) -> np.ndarray:
        """:func:`darcjax.deploy.scan_to_observation` with this export's observation layout."""
        return scan_to_observation(
            ranges,
            angle_min,
            angle_increment,
            range_min,
            range_max,
            goal_xy_robot,
            v,
            w,
            self.spec.observation,
            zero_is_no_return,
        )

    def _check_obs(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.spec.network.obs_size:
            raise ValueError(f"obs must be (N, {self.spec.network.obs_size}); got {obs.shape}")
        bad = np.argwhere(~np.isfinite(obs))
        if bad.size:
            row, col = (int(i) for i in bad[0])
            beams = self.spec.observation.beams
            what = f"beam {col}" if col < beams else self.spec.observation.extra[col - beams]
            raise ValueError(f"obs row {row}, column {col} ({what}) is {obs[row, col]}: not finite")
        return obs

    @staticmethod
    def _stop_if_not_finite(outputs: Outputs) -> Outputs:
        """``outputs`` with the command of any row whose action or command is not finite set to (0, 0)
        (a stop), so no command that leaves the runtime is NaN or infinite."""
        action, command, choice = outputs
        bad = ~(np.isfinite(action).all(axis=-1) & np.isfinite(command).all(axis=-1))
        if bad.any():
            command = np.where(bad[:, None], np.float32(0.0), command).astype(command.dtype)
        return action, command, choice


class TorchPolicy(PolicyModule, _Acting):
    """The exported policy as a torch module (eval mode, float32); ``forward`` as :class:`PolicyModule`."""

    def __init__(self, spec: PolicySpec, folder: Path | None = None) -> None:
        super().__init__(spec.network, spec.action)
        self.spec = spec
        self.folder = folder

    @torch.no_grad()
    def infer(self, obs: ArrayLike) -> Outputs:
        """obs (N, obs_size) -> numpy (action (N, 2), command (N, 2), actor (N,) int64). ValueError for a
        non-finite observation; a row whose outputs are not finite anyway commands (0, 0)."""
        # A copy: observations from jax arrays are read-only, which torch.from_numpy warns about.
        action, command, choice = self(torch.from_numpy(self._check_obs(obs).copy()))
        return self._stop_if_not_finite((action.numpy(), command.numpy(), choice.numpy()))


class OnnxPolicy(_Acting):
    """The exported ONNX model in onnxruntime (``session``); same outputs as :class:`TorchPolicy`."""

    def __init__(self, spec: PolicySpec, path: Path, **session_options: Any) -> None:
        try:
            import onnxruntime as ort
        except ImportError:  # pragma: no cover - depends on the install
            raise ImportError("backend='onnx' needs onnxruntime (pip install onnxruntime)") from None
        self.spec = spec
        self.path = path
        try:
            self.session = ort.InferenceSession(
                str(path), providers=["CPUExecutionProvider"], **session_options
            )
        except Exception as e:  # onnxruntime raises its own exception types
            raise ExportError(f"{path}: onnxruntime cannot load it ({e})") from None
        names = [o.name for o in self.session.get_outputs()]
        if names != list(ONNX_OUTPUTS):
            raise ExportError(f"{path}: outputs {names}, expected {list(ONNX_OUTPUTS)}")

    def infer(self, obs: ArrayLike) -> Outputs:
        """As :meth:`TorchPolicy.infer`."""
        action, command, choice = self.session.run(None, {ONNX_INPUT: self._check_obs(obs)})
        return self._stop_if_not_finite((action, command, choice))


ONNX_INPUT = "obs"
ONNX_OUTPUTS = ("action", "command", "actor")


def load_weights(folder: Path, spec: PolicySpec) -> dict[str, torch.Tensor]:
    """The checked weights of an export; ExportError if missing, truncated or not matching ``spec``."""
    from safetensors import SafetensorError, safe_open

    path = folder / speclib.WEIGHTS_FILE
    if not path.is_file():
        raise ExportError(f"{path}: missing; the export folder is incomplete")
    try:
        with safe_open(str(path), framework="pt") as f:
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open has no __iter__
    except (SafetensorError, OSError, ValueError) as e:
        raise ExportError(f"{path}: not a readable safetensors file ({e}); truncated or corrupt?") from None
    want = spec.network.tensor_shapes()
    got = {k: tuple(v.shape) for k, v in tensors.items()}
    if got != want:
        missing = sorted(set(want) - set(got))
        extra = sorted(set(got) - set(want))
        wrong = sorted(k for k in set(want) & set(got) if want[k] != got[k])
        details = [f"missing {missing[:4]}" if missing else "", f"unexpected {extra[:4]}" if extra else ""]
        details += [
            f"{k}: {list(got[k])} in the file, {list(want[k])} per {speclib.SPEC_FILE}" for k in wrong[:4]
        ]
        raise ExportError(
            f"{path} does not match the network in {speclib.SPEC_FILE}: " + "; ".join(d for d in details if d)
        )
    speclib.check_file(folder, speclib.WEIGHTS_FILE, spec)
    bad = sorted(k for k, v in tensors.items() if not bool(torch.isfinite(v).all()))
    if bad:
        raise ExportError(f"{path}: {', '.join(bad[:4])} hold NaN or infinite weights; the policy cannot act")
    return {k: v.to(torch.float32) for k, v in tensors.items()}


def build_module(
    spec: PolicySpec, weights: dict[str, torch.Tensor], folder: Path | None = None
) -> TorchPolicy:
    """A :class:`TorchPolicy` in eval mode with ``weights`` (names and shapes already checked)."""
    module = TorchPolicy(spec, folder)
    module.load_state_dict(weights, strict=True)
    return module.eval()


def load_policy(path: str | Path, backend: str = "torch", **session_options: Any) -> TorchPolicy | OnnxPolicy:
    """Load an export written by ``python -m darcjax.export``.

    ``path``: the export folder (or a file in it; a ``.onnx`` path selects the ONNX backend), or the name
    of a policy shipped with the package in ``darcjax/policies/`` (:func:`darcjax.deploy.shipped.shipped_names`
    lists them) where no such folder exists. ``backend``:
    ``"torch"`` -> :class:`TorchPolicy` (a torch module); ``"onnx"`` -> :class:`OnnxPolicy` (an onnxruntime
    session, ``policy.onnx`` must be present). Raises ExportError for a missing, truncated or mismatched
    export, naming the file.
    """
    path = shipped.resolve(path)
    if path.suffix == ".onnx":
        backend = "onnx"
    folder = path.parent if path.is_file() or path.suffix in (".json", ".onnx", ".safetensors") else path
    if not folder.is_dir():
        names = shipped.shipped_names()
        known = f" (shipped policies: {', '.join(names)})" if names else ""
        raise ExportError(f"{folder}: no such export folder{known}")
    spec = speclib.read_spec(folder)
    if backend == "torch":
        return build_module(spec, load_weights(folder, spec), folder)
    if backend == "onnx":
        onnx_path = speclib.check_file(folder, speclib.ONNX_FILE, spec)
        return OnnxPolicy(spec, onnx_path, **session_options)
    raise ValueError(f"backend must be 'torch' or 'onnx', got {backend!r}")


__all__ = [
    "ONNX_INPUT",
    "ONNX_OUTPUTS",
    "OnnxPolicy",
    "TorchPolicy",
    "build_module",
    "load_policy",
    "load_weights",
]
