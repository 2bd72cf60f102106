"""The picture of ``render_mode="rgb_array"``: a three-trace scope of the last
``window_seconds`` of an episode, rasterized with numpy (no plotting library per frame).

Top: the rate error e1 of pitch (amber) and yaw (cyan) against the envelope
+-delta1 h1(t) (green band; an error outside it is a breach). Middle: the voltages u, on
+-u_max. Bottom: the carrier rate w(t). Time runs left to right, newest sample at the right
edge once the window is full; each panel's top left corner names it and its unit (the
top one also the axes' colours), the top right corner shows the episode clock in seconds.
Each panel's vertical scale is symmetric about zero: the error panel spans 1.2 times the
larger of the envelope and the error, the carrier panel 1.2 times the largest |w|.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from typing import Any

import numpy as np
from numpy.typing import NDArray

WIDTH, HEIGHT = 480, 360
"""Frame size in pixels."""
WINDOW_SECONDS = 0.5
"""Width of the sliding window, s."""
FRAMES_PER_SECOND = 50
"""New pictures per second of episode time; in between, the last one is returned again."""

_BACKGROUND = (14, 14, 22)
_PANEL = (22, 22, 32)
_GRID = (52, 52, 70)
_ENVELOPE = (30, 70, 42)
_ENVELOPE_EDGE = (90, 190, 110)
_AXES = ((255, 176, 40), (70, 200, 255))  # pitch, yaw
_TEXT = (200, 200, 215)
_MARGIN = 6

# 3x5 glyphs of the panel labels and the clock readout, one string of five rows per
# character.
_GLYPHS = {
    "A": "010101111101101",
    "C": "011100100100011",
    "D": "110101101101110",
    "E": "111100110100111",
    "G": "011100101101011",
    "H": "101101111101101",
    "I": "111010010010111",
    "L": "100100100100111",
    "O": "010101101101010",
    "P": "110101110100100",
    "R": "110101110101101",
    "S": "011100010001110",
    "T": "111010010010010",
    "V": "101101101101010",
    "W": "101101111111101",
    "Y": "101101010010010",
    "/": "001001010100100",
    "(": "010100100100010",
    ")": "010001001001010",
    "0": "111101101101111",
    "1": "010110010010111",
    "2": "111001111100111",
    "3": "111001111001111",
    "4": "101101111001001",
    "5": "111100111001111",
    "6": "111100111101111",
    "7": "111001010010010",
    "8": "111101111101111",
    "9": "111101111001111",
    ".": "000000000000010",
    "s": "011100010001110",
    " ": "000000000000000",
}


class Scope:
    """Sliding-window histories of ``num`` instances and their pictures.

    Args:
        num: instances recorded (the first ``num`` of a batch).
        dt: control period, s.
        u_max: voltage limit, V (the voltage panel's scale), or None for autoscale.
    """

    def __init__(self, num: int, dt: float, u_max: float | None):
        self.dt = dt
        self.u_max = u_max
        self.length = max(2, round(WINDOW_SECONDS / dt))
        self.frame_steps = max(1, round(1.0 / (FRAMES_PER_SECOND * dt)))
        shape = (num, self.length)
        self.time = np.zeros(shape)
        self.error = np.zeros((*shape, 2))
        self.bound = np.zeros(shape)
        self.voltage = np.zeros((*shape, 2))
        self.carrier = np.zeros((*shape, 2))
        self.count = np.zeros(num, dtype=np.int64)  # samples since the episode started
        self._frames: list[NDArray[np.uint8] | None] = [None] * num
        self._drawn_at = np.full(num, -1, dtype=np.int64)

    def clear(self, where: NDArray[np.bool_] | None = None) -> None:
        """Forgets the history of the instances where ``where`` is True (all if None)."""
        if where is None:
            self.count[:] = 0
        else:
            self.count[where] = 0

    def record(
        self,
        time: NDArray[np.float64],
        error: NDArray[np.float64],
        bound: NDArray[np.float64],
        voltage: NDArray[np.float64],
        carrier: NDArray[np.float64],
    ) -> None:
        """Appends one sample per instance: episode clock (num,), s; rate error (num, 2),
        rad/s; envelope half-width (num,), rad/s; voltage (num, 2), V; carrier rate
        (num, 2), rad/s. An instance whose clock went back (a new episode) starts over."""
        last = self.time[np.arange(len(self.count)), (self.count - 1) % self.length]
        self.count[(self.count > 0) & (time < last)] = 0
        slot = self.count % self.length
        rows = np.arange(len(self.count))
        self.time[rows, slot] = time
        self.error[rows, slot] = error
        self.bound[rows, slot] = bound
        self.voltage[rows, slot] = voltage
        self.carrier[rows, slot] = carrier
        self.count += 1

    def frame(self, i: int) -> NDArray[np.uint8]:
        """The picture of instance ``i``, (HEIGHT, WIDTH, 3) uint8, read-only: redrawn
        once per ``frame_steps`` samples, the same array in between."""
        count = int(self.count[i])
        step = count // self.frame_steps
        frame = self._frames[i]
        if frame is None or step != self._drawn_at[i]:
            frame = self._draw(i)
            frame.flags.writeable = False
            self._frames[i], self._drawn_at[i] = frame, step
        return frame

    def _draw(self, i: int) -> NDArray[np.uint8]:
        image = _template().copy()
        count = int(self.count[i])
        n = min(count, self.length)
        if n:
            order = np.arange(count - n, count) % self.length
            time = self.time[i, order]
            t_start = max(0.0, time[-1] - WINDOW_SECONDS)
            x = (time - t_start) / WINDOW_SECONDS * (WIDTH - 2 * _MARGIN - 1) + _MARGIN
            columns = np.clip(np.round(x).astype(np.int64), _MARGIN, WIDTH - _MARGIN - 1)
            error, bound = self.error[i, order], self.bound[i, order]
            voltage, carrier = self.voltage[i, order], self.carrier[i, order]
            spans = (
                1.2 * max(float(bound[-1]), _peak(error), 1e-9),
                1.05 * self.u_max if self.u_max else 1.2 * max(_peak(voltage), 1e-9),
                1.2 * max(_peak(carrier), 1e-6),
            )
            for (top, h), span, traces in zip(
                _PANELS, spans, (error, voltage, carrier), strict=True
            ):
                if traces is error:
                    _band(image, top, h, columns, bound / span)
                for axis in (1, 0):  # pitch drawn last, on top
                    _trace(image, top, h, columns, traces[:, axis] / span, _AXES[axis])
        where, pixels = _labels()
        image[where] = pixels
        clock = f"{self.time[i, (count - 1) % self.length] if count else 0.0:6.3f} s"
        _text(image, clock, WIDTH - _MARGIN - 4 - len(clock) * 8, _MARGIN + 4)
        return image


_Image = NDArray[np.uint8]
_Ints = NDArray[np.int64]
_HEIGHT_PANEL = (HEIGHT - 4 * _MARGIN) // 3
_PANELS = [(_MARGIN + k * (_HEIGHT_PANEL + _MARGIN), _HEIGHT_PANEL) for k in range(3)]
_LABELS = ("RATE ERROR (RAD/S)", "VOLTAGE (V)", "CARRIER RATE (RAD/S)")
_TEMPLATE: list[NDArray[np.uint8]] = []
_LABEL_LAYER: list[tuple[NDArray[np.bool_], NDArray[np.uint8]]] = []


def _template() -> NDArray[np.uint8]:
    """The empty scope: background, panels and their grid lines (drawn once)."""
    if not _TEMPLATE:
        image = np.empty((HEIGHT, WIDTH, 3), dtype=np.uint8)
        image[:] = _BACKGROUND
        for top, h in _PANELS:
            panel = image[top : top + h, _MARGIN : WIDTH - _MARGIN]
            panel[:] = _PANEL
            panel[h // 4] = panel[h // 2] = panel[3 * h // 4] = _GRID
        _TEMPLATE.append(image)
    return _TEMPLATE[0]


def _labels() -> tuple[NDArray[np.bool_], NDArray[np.uint8]]:
    """The panel labels and the axes' colours (drawn once, painted over the traces so that
    they stay legible): where their pixels are, and the pixels."""
    if not _LABEL_LAYER:
        layer = np.zeros((HEIGHT, WIDTH, 3), dtype=np.uint8)
        for (top, _), label in zip(_PANELS, _LABELS, strict=True):
            _text(layer, label, 2 * _MARGIN, top + 4)
        left = 2 * _MARGIN + (len(_LABELS[0]) + 1) * 8
        for name, colour in zip(("PITCH", "YAW"), _AXES, strict=True):
            _text(layer, name, left, _MARGIN + 4, colour=colour)
            left += (len(name) + 1) * 8
        where = layer.max(axis=2) > 0
        _LABEL_LAYER.append((where, layer[where]))
    return _LABEL_LAYER[0]


def _peak(values: NDArray[np.float64]) -> float:
    finite = np.abs(values[np.isfinite(values)])
    return float(finite.max()) if finite.size else 0.0


def _rows(top: int, h: int, scaled: NDArray[np.float64]) -> NDArray[np.int64]:
    """Pixel rows of values scaled to [-1, 1] (clipped to the panel; NaN at the middle)."""
    y = top + (h - 1) * (0.5 - 0.5 * np.nan_to_num(np.clip(scaled, -1.0, 1.0)))
    return np.round(y).astype(np.int64)


def _runs(
    image: _Image, columns: _Ints, lo: _Ints, hi: _Ints, colour: tuple[int, int, int]
) -> None:
    """Paints rows lo..hi (inclusive) of each of ``columns``, touching only those pixels."""
    length = hi - lo + 1
    keep = length > 0
    columns, lo, length = columns[keep], lo[keep], length[keep]
    offsets = np.arange(int(length.sum())) - np.repeat(np.cumsum(length) - length, length)
    image[np.repeat(lo, length) + offsets, np.repeat(columns, length)] = colour


def _trace(
    image: _Image,
    top: int,
    h: int,
    columns: _Ints,
    scaled: NDArray[np.float64],
    colour: tuple[int, int, int],
) -> None:
    """A polyline through the samples: in each column, the rows between consecutive
    samples (so steep edges stay connected)."""
    y = _rows(top, h, scaled)
    previous = np.concatenate([y[:1], y[:-1]])
    col_lo = np.full(WIDTH, HEIGHT, dtype=np.int64)
    col_hi = np.full(WIDTH, -1, dtype=np.int64)
    np.minimum.at(col_lo, columns, np.minimum(y, previous))
    np.maximum.at(col_hi, columns, np.maximum(y, previous))
    drawn = np.flatnonzero(col_hi >= 0)
    _runs(image, drawn, col_lo[drawn], col_hi[drawn], colour)


def _band(
    image: _Image, top: int, h: int, columns: _Ints, scaled_bound: NDArray[np.float64]
) -> None:
    """The envelope +-bound: a filled band with its edges."""
    widest = np.zeros(WIDTH)
    np.maximum.at(widest, columns, np.nan_to_num(scaled_bound))
    drawn = np.unique(columns)
    upper, lower = _rows(top, h, widest[drawn]), _rows(top, h, -widest[drawn])
    _runs(image, drawn, upper, lower, _ENVELOPE)
    image[upper, drawn] = _ENVELOPE_EDGE
    image[lower, drawn] = _ENVELOPE_EDGE


def _text(
    image: _Image,
    text: str,
    left: int,
    top: int,
    scale: int = 2,
    colour: tuple[int, int, int] = _TEXT,
) -> None:
    for k, char in enumerate(text):
        glyph = np.array([int(b) for b in _GLYPHS[char]], dtype=bool).reshape(5, 3)
        glyph = glyph.repeat(scale, axis=0).repeat(scale, axis=1)
        x = left + k * 4 * scale
        image[top : top + 5 * scale, x : x + 3 * scale][glyph] = colour


class Window:
    """``render_mode="human"``: the pictures in a matplotlib window, in real time."""

    @staticmethod
    def unavailable() -> str | None:
        """Why no window can open here (no display, no matplotlib), or None."""
        if sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        ):
            return (
                "render_mode='human' needs a display (neither DISPLAY nor WAYLAND_DISPLAY "
                "is set); use render_mode='rgb_array' (e.g. with gymnasium's RecordVideo)"
            )
        if importlib.util.find_spec("matplotlib") is None:
            return "render_mode='human' needs matplotlib: pip install 'gimbal-gym[reproduce]'"
        return None

    def __init__(self) -> None:
        import matplotlib.pyplot as plt

        self._plt = plt
        plt.ion()
        self._figure, axes = plt.subplots(figsize=(WIDTH / 100, HEIGHT / 100), dpi=100)
        self._figure.subplots_adjust(0, 0, 1, 1)
        axes.set_axis_off()
        self._axes = axes
        self._image: Any = None
        self._shown: Any = None

    def show(self, frames: Any, seconds: float) -> None:
        """Shows ``frames`` (one picture, or a tuple side by side) if they are new, then
        waits ``seconds`` (one picture interval of episode time)."""
        first = frames if isinstance(frames, np.ndarray) else frames[0]
        if first is self._shown:
            return
        self._shown = first
        picture = frames if isinstance(frames, np.ndarray) else np.concatenate(frames, axis=1)
        if self._image is None:
            self._image = self._axes.imshow(picture)
        else:
            self._image.set_data(picture)
        self._plt.pause(seconds)

    def close(self) -> None:
        self._plt.close(self._figure)
