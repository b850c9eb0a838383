"""Torch-only runtime for exported policies: load, build observations from real scans, act, limit commands.

Importing this package needs torch and numpy only (onnxruntime for ``backend="onnx"``, safetensors to read
weights); it never imports jax, flax, mujoco or the simulator.

    policy = load_policy("exported/NAME")             # a torch module; backend="onnx" for onnxruntime
    limiter = policy.limiter()                         # wheel envelope and acceleration limit, from rest
    obs = policy.observation(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_min,
                             scan.range_max, goal_xy_robot, v, w)
    v, w = limiter(policy.act(obs))                    # what the simulator would have driven

``policy.act`` applies the acting rule and the action mapping only; :class:`CommandLimiter` adds the
simulator's wheel envelope and acceleration limit given the previous command.
"""

from darcjax.deploy.limits import CommandLimiter, acceleration_limit, fit_envelope, wheel_envelope
from darcjax.deploy.observation import DEFAULT_OBSERVATION, beam_ranges, goal_features, scan_to_observation
from darcjax.deploy.policy import OnnxPolicy, TorchPolicy, load_policy
from darcjax.deploy.spec import FORMAT_VERSION, ExportError, PolicySpec, read_spec

__all__ = [
    "DEFAULT_OBSERVATION",
    "FORMAT_VERSION",
    "CommandLimiter",
    "ExportError",
    "OnnxPolicy",
    "PolicySpec",
    "TorchPolicy",
    "acceleration_limit",
    "fit_envelope",
    "beam_ranges",
    "goal_features",
    "load_policy",
    "read_spec",
    "scan_to_observation",
    "wheel_envelope",
]
