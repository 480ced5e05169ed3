"""Sensors: the carriage's optical encoder and the IR camera that tracks the surgeon.

Encoder ([1], Table 1): 4 opaque sectors per screw revolution, so a count every
``pitch / 4`` of travel (0.3125 mm on y and z, 0.375 mm on x). A count is registered
when the carriage crosses a sector edge; edges sit half a count from the grid points
so that the reading ``count * resolution`` is the position rounded to the nearest
count. Two modes:

* ``"quadrature"``: two channels in quadrature, the count follows the true motion.
* ``"single_channel"``: the paper's encoder. One channel cannot tell direction, so
  every edge is counted in the direction of the commanded voltage; while the carriage
  coasts against the command, counts go the wrong way ([1]: accumulated drift).

IR camera ([1], Detection System): a Wii-remote camera, 1024 x 768 pixels at
0.586 mm/pixel (x, z) or 0.576 mm/pixel (y), reporting at 100 Hz; the blob centroid is
quantised to the pixel, with Gaussian noise, dropouts and optional stray-IR outliers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from telesurg_env.params import IRCameraParams

__all__ = ["ENCODER_MODES", "encoder_count", "ir_frames"]

ENCODER_MODES = ("quadrature", "single_channel")


def encoder_count(x_m: np.ndarray | float, resolution_m: np.ndarray | float) -> np.ndarray | float:
    """Index of the encoder grid point nearest to ``x_m`` (edges at half counts).

    The one definition of the encoder's grid outside the compiled kernel (whose
    ``_count`` is the same rounding). Two Python floats give a float (the scalar
    simulator's hot path); anything else an array.

    Examples
    --------
    >>> encoder_count(0.47e-3, 0.3125e-3), encoder_count(0.46e-3, 0.3125e-3)
    (2.0, 1.0)
    """
    if type(x_m) is float and type(resolution_m) is float:
        return float(math.floor(x_m / resolution_m + 0.5))
    return np.floor(np.asarray(x_m) / resolution_m + 0.5)


def ir_frames(
    true_m: np.ndarray,
    cam: IRCameraParams,
    rngs: Mapping[str, np.random.Generator] | Sequence[Mapping[str, np.random.Generator]],
) -> tuple[np.ndarray, np.ndarray]:
    """Camera readings of the true positions at the frame times.

    ``rngs`` holds the streams ``"ir_noise"``, ``"ir_outlier"`` and ``"ir_dropout"``;
    for N episodes at once, ``true_m`` has one row per episode and ``rngs`` is one such
    mapping per row (each row draws from its own streams exactly what it would alone).
    Returns ``(reading_m, detected)``: ``reading_m`` is pixel-quantised and clipped to
    the field of view (centred on 0); ``detected`` is False for a dropped frame (no
    blob: nothing is sent and the receiver holds its last value).
    """
    res = cam.resolution_m
    half = 0.5 * cam.field_of_view_m
    shape = true_m.shape
    if isinstance(rngs, Mapping):
        rows: Sequence[Mapping[str, np.random.Generator]] = [rngs]
        per_row = shape
    else:
        rows = rngs
        if true_m.ndim != 2 or len(rows) != shape[0]:
            raise ValueError(
                f"ir_frames: true_m must have one row per streams mapping ({len(rows)}), "
                f"got shape {shape}"
            )
        per_row = shape[1:]

    def draw(name: str, size: tuple[int, ...], normal: bool = False) -> np.ndarray:
        # Each row's draws go straight into its row (the same numbers as size=size).
        out = np.empty((len(rows), *size))
        for r, row in zip(rows, out, strict=True):
            if normal:
                r[name].standard_normal(out=row)
            else:
                r[name].random(out=row)
        return out[0] if isinstance(rngs, Mapping) else out

    # true + noise_px res z, then pixel-quantised and clipped: in place, in one array.
    noisy = np.asarray(draw("ir_noise", per_row, normal=True))
    noisy *= cam.noise_px * res
    noisy += true_m
    if cam.outlier_prob > 0:
        u = draw("ir_outlier", (*per_row, 2))
        noisy = np.where(u[..., 0] < cam.outlier_prob, (2 * u[..., 1] - 1) * half, noisy)
    reading = np.divide(noisy, res, out=noisy)
    np.round(reading, out=reading)
    reading *= res
    np.clip(reading, -half, half, out=reading)
    detected = draw("ir_dropout", per_row) >= cam.dropout_prob
    return reading, detected
