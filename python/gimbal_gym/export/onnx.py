"""ONNX export of an SB3 MLP controller, through ``torch.onnx.export`` (TorchScript
exporter, ``dynamo=False``), run with onnxruntime.

The graph is the whole controller of :class:`gimbal_gym.export.controllers.Mlp`, its memory
an explicit input and output, so that one call is one control period of N instances:

    inputs   obs    float32 (N, obs_dim)       the observation
             state  float64 (N, STATE)         the memory from the previous call (zeros at start)
    outputs  action float64 (N, 2)             normalized voltage u / u_max per axis
             next_state float64 (N, STATE)     to feed to the next call

``state`` holds, per axis, the last command, the residual PID's integral, derivative and
previous error, a primed flag, and with ``delay = 1`` the held action ((N, 10) or (N, 12));
rows whose time field is 0 are cleared first, as the C export does. The normalization and
the residual PID run in float64 and the network in float32, as the original does.
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gimbal_gym._core import ShapeError
from gimbal_gym.export import ExportError
from gimbal_gym.export.controllers import PREVIOUS_ACTION, TIME, Controller, Mlp

__all__ = ["OnnxPolicy", "onnx_bytes", "state_width"]


def state_width(delay: int) -> int:
    """Entries of the graph's state per instance."""
    return 10 + 2 * delay


def _module(ctrl: Mlp, delay: int) -> Any:
    import torch

    class Controller(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.layers = torch.nn.ModuleList()
            for w, b in ctrl.layers:
                layer = torch.nn.Linear(w.shape[1], w.shape[0])
                with torch.no_grad():
                    layer.weight.copy_(torch.from_numpy(w))
                    layer.bias.copy_(torch.from_numpy(b))
                self.layers.append(layer)
            d = ctrl.obs_dim
            mean = ctrl.obs_mean if ctrl.obs_mean is not None else np.zeros(d)
            std = ctrl.obs_std if ctrl.obs_std is not None else np.ones(d)
            self.mean: Any = torch.from_numpy(np.asarray(mean, dtype=np.float64))
            self.std: Any = torch.from_numpy(np.asarray(std, dtype=np.float64))

        def forward(self, obs: Any, state: Any) -> Any:
            start = (obs[:, TIME : TIME + 1] == 0.0).expand_as(state)
            state = torch.where(start, torch.zeros_like(state), state)
            command = state[:, 0:2]
            prev = command.float().double()
            o = obs.double()
            pa0, pa1 = PREVIOUS_ACTION
            o = torch.cat(
                [o[:, :pa0], prev[:, 0:1], o[:, pa0 + 1 : pa1], prev[:, 1:2], o[:, pa1 + 1 :]],
                dim=1,
            )
            if ctrl.obs_mean is not None:
                o = torch.clamp((o - self.mean) / self.std, -ctrl.clip_obs, ctrl.clip_obs)
            h = o.float()
            for k, layer in enumerate(self.layers):
                h = layer(h)
                if k < len(self.layers) - 1:
                    h = torch.tanh(h) if ctrl.activation == "tanh" else torch.relu(h)
            if ctrl.squash:
                h = torch.tanh(h)
            c = torch.clamp(h, -1.0, 1.0).double()
            parts = [c]
            if ctrl.residual_pid:
                p = ctrl.residual_pid
                u_max, tau, dt = p["u_max"], p["derivative_filter"], ctrl.dt
                error = -torch.cat([obs[:, 0:1], obs[:, 7:8]], dim=1).double()
                integral, derivative = state[:, 2:4], state[:, 4:6]
                primed = state[:, 8:10] > 0.5
                previous = torch.where(primed, state[:, 6:8], error)
                derivative = torch.where(primed, derivative, torch.zeros_like(derivative))
                d = (tau * derivative + p["kd"] * (error - previous)) / (tau + dt)
                pp = p["kp"] * error
                step = (p["ki"] * dt) * error
                i = torch.clamp(integral + step, -u_max, u_max)
                unclamped = pp + i + d + 0.0
                i = torch.where((unclamped.abs() > u_max) & (step * unclamped > 0.0), integral, i)
                u = torch.clamp(pp + i + d + 0.0, -u_max, u_max)
                y = torch.clamp(u * (1.0 / u_max) + ctrl.residual_scale * c, -1.0, 1.0)
                parts += [i, d, error]
            else:
                y = c
                parts += [state[:, 2:8]]
            parts.append(torch.ones_like(c))
            if delay:
                parts.append(y)
                y = state[:, 10:12]
            return y, torch.cat(parts, dim=1)

    return Controller().eval()


def onnx_bytes(ctrl: Controller, delay: int = 0) -> bytes:
    """The ONNX model of ``ctrl`` (an SB3 MLP; ExportError for a classical law)."""
    if not isinstance(ctrl, Mlp):
        raise ExportError(
            f"--format onnx: {ctrl.label} has no ONNX export (docs/export.md says why); "
            "use --format c"
        )
    try:
        import torch
    except ImportError as e:  # pragma: no cover - torch comes with the sb3 extra
        raise ExportError("--format onnx needs torch: pip install 'gimbal-gym[sb3,export]'") from e
    module = _module(ctrl, delay)
    obs = torch.zeros((1, ctrl.obs_dim), dtype=torch.float32)
    state = torch.zeros((1, state_width(delay)), dtype=torch.float64)
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        # The TorchScript exporter announces its own deprecation in favour of dynamo's.
        warnings.simplefilter("ignore", DeprecationWarning)
        _export(torch, module, obs, state, buffer)
    return buffer.getvalue()


def _export(torch: Any, module: Any, obs: Any, state: Any, buffer: io.BytesIO) -> None:
    torch.onnx.export(
        module,
        (obs, state),
        buffer,
        input_names=["obs", "state"],
        output_names=["action", "next_state"],
        dynamic_axes={k: {0: "n"} for k in ("obs", "state", "action", "next_state")},
        dynamo=False,
    )


def write_onnx(data: bytes, out: str | os.PathLike[str], name: str) -> Path:
    """Writes ``NAME.onnx`` into the directory ``out``."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{name}.onnx"
    path.write_bytes(data)
    return path


class OnnxPolicy:
    """An ONNX controller run by onnxruntime (one thread) as a batched policy, its state
    kept between calls."""

    def __init__(self, data: bytes, num_envs: int, command_from_obs: bool = False):
        try:
            import onnx
            import onnxruntime as ort  # type: ignore[import-untyped]
        except ImportError as e:
            raise ExportError(
                "ONNX checks need onnx and onnxruntime: pip install 'gimbal-gym[export]'"
            ) from e
        onnx.checker.check_model(onnx.load_from_string(data))
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        self._session = ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
        width = int(self._session.get_inputs()[1].shape[1] or 10)
        self.num_envs = int(num_envs)
        self._state = np.zeros((self.num_envs, width))
        #: Take the previous command from the observation (the open-loop check's inputs).
        self.command_from_obs = command_from_obs

    def __call__(self, obs: ArrayLike) -> NDArray[np.float64]:
        x = np.ascontiguousarray(obs, dtype=np.float32)
        if x.shape[0] != self.num_envs:
            raise ShapeError(f"obs: the ONNX policy takes {self.num_envs} rows, got {x.shape}")
        if self.command_from_obs:
            self._state[:, 0:2] = x[:, list(PREVIOUS_ACTION)]
        action, self._state = self._session.run(None, {"obs": x, "state": self._state})
        return np.asarray(action, dtype=np.float64)
