"""Frames for ``render_mode="rgb_array"`` / ``"human"``, drawn with NumPy only.

One horizontal band per axis: the screw and its end stops (grey), the home switch
(black tick), the carriage (blue block at its true position), the surgeon's true
position (green marker), the reference as received (red marker) and the encoder
reading (orange marker), the axis's name in its top-right corner, and under the first
band a legend of the markers' colours. Gymnasium's ``RecordVideo`` takes these frames
as they are; the envs set ``metadata["render_fps"]`` to ``1 / dt`` (one frame per
control period), so that a recorded video runs in real time.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "BAND_HEIGHT_PX",
    "LEGEND",
    "WIDTH_PX",
    "FramePresenter",
    "HumanWindow",
    "draw_bands",
    "draw_text",
]

WIDTH_PX = 480
BAND_HEIGHT_PX = 72
_MARGIN = 24
_GREY = (150, 150, 150)
_BLUE = (40, 90, 200)
_GREEN = (30, 160, 60)
_RED = (210, 40, 40)
_ORANGE = (240, 150, 20)
_BLACK = (0, 0, 0)


#: The legend under the first band: (label, colour) per marker.
LEGEND = (
    ("CARRIAGE", _BLUE),
    ("SURGEON", _GREEN),
    ("RECEIVED", _RED),
    ("ENCODER", _ORANGE),
    ("HOME", _BLACK),
)

# A 3 x 5 pixel font for the labels (NumPy only, no font files).
_GLYPHS = {
    "A": (".#.", "#.#", "###", "#.#", "#.#"),
    "C": (".##", "#..", "#..", "#..", ".##"),
    "D": ("##.", "#.#", "#.#", "#.#", "##."),
    "E": ("###", "#..", "##.", "#..", "###"),
    "G": (".##", "#..", "#.#", "#.#", ".##"),
    "H": ("#.#", "#.#", "###", "#.#", "#.#"),
    "I": ("###", ".#.", ".#.", ".#.", "###"),
    "L": ("#..", "#..", "#..", "#..", "###"),
    "M": ("#.#", "###", "#.#", "#.#", "#.#"),
    "N": ("##.", "#.#", "#.#", "#.#", "#.#"),
    "O": (".#.", "#.#", "#.#", "#.#", ".#."),
    "P": ("##.", "#.#", "##.", "#..", "#.."),
    "R": ("##.", "#.#", "##.", "#.#", "#.#"),
    "S": (".##", "#..", ".#.", "..#", "##."),
    "T": ("###", ".#.", ".#.", ".#.", ".#."),
    "U": ("#.#", "#.#", "#.#", "#.#", "###"),
    "V": ("#.#", "#.#", "#.#", "#.#", ".#."),
    "X": ("#.#", "#.#", ".#.", "#.#", "#.#"),
    "Y": ("#.#", "#.#", ".#.", ".#.", ".#."),
    "Z": ("###", "..#", ".#.", "#..", "###"),
    " ": ("...", "...", "...", "...", "..."),
}
_GLYPH_MASKS = {c: np.array([[p == "#" for p in row] for row in g]) for c, g in _GLYPHS.items()}
_GLYPH_W, _GLYPH_H = 3, 5


def text_width_px(text: str) -> int:
    """Width of ``text`` drawn by :func:`draw_text` (one pixel between letters)."""
    return max(0, len(text) * (_GLYPH_W + 1) - 1)


def draw_text(
    frame: np.ndarray, text: str, x: int, y: int, color: tuple[int, int, int] = _BLACK
) -> int:
    """Draw ``text`` (the letters of :data:`LEGEND` and the axis names) with its top-left
    corner at column ``x``, row ``y``; returns the column after it. Letters outside the
    frame are clipped; an unknown character raises ``ValueError``."""
    for ch in text.upper():
        mask = _GLYPH_MASKS.get(ch)
        if mask is None:
            raise ValueError(f"text: no glyph for {ch!r} (letters {sorted(_GLYPH_MASKS)})")
        region = frame[y : y + _GLYPH_H, x : x + _GLYPH_W]
        region[mask[: region.shape[0], : region.shape[1]]] = color
        x += _GLYPH_W + 1
    return x


def _legend(frame: np.ndarray, top: int) -> None:
    """A swatch and a label per marker, along the bottom of the band at ``top``."""
    y = top + BAND_HEIGHT_PX - 2 - _GLYPH_H
    x = _MARGIN
    for label, color in LEGEND:
        frame[y : y + _GLYPH_H, x : x + 4] = color
        x = draw_text(frame, label, x + 6, y, color) + 8


def _col(x: float, lo: float, hi: float) -> int:
    frac = (x - lo) / (hi - lo)
    return int(round(_MARGIN + np.clip(frac, -0.02, 1.02) * (WIDTH_PX - 2 * _MARGIN)))


def draw_bands(bands: Sequence[dict[str, Any]]) -> np.ndarray:
    """Draw one band per axis. Each dict has ``lo``, ``hi``, ``home``, ``position``,
    ``surgeon``, ``received``, ``encoder`` (m) and optionally ``label_level`` in [0, 1]
    (a bar in the band's left margin, e.g. the armature voltage) and ``name`` (the
    axis's name, drawn in the top-right corner). The first band carries the legend."""
    frame = np.full((BAND_HEIGHT_PX * len(bands), WIDTH_PX, 3), 255, dtype=np.uint8)
    for i, b in enumerate(bands):
        top = i * BAND_HEIGHT_PX
        mid = top + BAND_HEIGHT_PX // 2
        lo, hi = b["lo"], b["hi"]
        x_lo, x_hi = _col(lo, lo, hi), _col(hi, lo, hi)
        frame[mid - 1 : mid + 2, x_lo:x_hi] = _GREY
        frame[mid - 14 : mid + 15, x_lo - 3 : x_lo] = _GREY
        frame[mid - 14 : mid + 15, x_hi : x_hi + 3] = _GREY
        h = _col(b["home"], lo, hi)
        frame[mid + 4 : mid + 16, h : h + 2] = _BLACK
        c = _col(b["position"], lo, hi)
        frame[mid - 10 : mid + 11, max(c - 8, 0) : c + 9] = _BLUE
        for key, color, y0, y1 in (
            ("surgeon", _GREEN, top + 2, top + 14),
            ("received", _RED, top + 14, top + 24),
            ("encoder", _ORANGE, mid + 16, mid + 28),
        ):
            m = _col(b[key], lo, hi)
            frame[y0:y1, max(m - 2, 0) : m + 3] = color
        level = b.get("label_level")
        if level is not None:
            n = int(round(np.clip(abs(level), 0, 1) * (BAND_HEIGHT_PX - 8)))
            frame[top + BAND_HEIGHT_PX - 4 - n : top + BAND_HEIGHT_PX - 4, 4:10] = (
                _RED if level < 0 else _BLUE
            )
        name = b.get("name")
        if name:
            draw_text(frame, name, WIDTH_PX - 4 - text_width_px(name), top + 3)
        if i == 0:
            _legend(frame, top)
        frame[top + BAND_HEIGHT_PX - 1, :] = 220
    return frame


class HumanWindow:
    """A pygame window for ``render_mode="human"`` (pygame is optional)."""

    def __init__(self, metadata_fps: float) -> None:
        try:
            import pygame
        except ImportError as err:  # pragma: no cover - depends on the extra
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                'render_mode="human" needs pygame: pip install pygame'
            ) from err
        self.pygame = pygame
        self.fps = metadata_fps
        self.screen: Any = None
        self.clock = pygame.time.Clock()

    def show(self, frame: np.ndarray) -> None:
        pg = self.pygame
        if self.screen is None:
            pg.display.init()
            self.screen = pg.display.set_mode((frame.shape[1], frame.shape[0]))
        surf = pg.surfarray.make_surface(np.transpose(frame, (1, 0, 2)))
        self.screen.blit(surf, (0, 0))
        pg.event.pump()
        pg.display.flip()
        self.clock.tick(self.fps)

    def close(self) -> None:
        if self.screen is not None:
            self.pygame.display.quit()
            self.screen = None


class FramePresenter:
    """Mixin for the envs: return an ``rgb_array`` frame, or show it in a window."""

    render_mode: str | None
    metadata: dict[str, Any]
    _window: HumanWindow | None = None

    def _present(self, frame: np.ndarray) -> np.ndarray | None:
        if self.render_mode == "human":
            if self._window is None:
                self._window = HumanWindow(self.metadata["render_fps"])
            self._window.show(frame)
            return None
        return frame

    def close(self) -> None:
        """Close the ``human`` window, if any."""
        if self._window is not None:
            self._window.close()
            self._window = None
