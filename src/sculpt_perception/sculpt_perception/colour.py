"""Colour rules that keep clay points: ranges in CIELAB or HSV, vectorised over (N, 3) uint8."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sculpt_core.cell_config import COLOUR_CHANNELS, ColourConfig

# sRGB (D65) -> XYZ
_RGB_TO_XYZ = np.array([[0.4124564, 0.3575761, 0.1804375],
                        [0.2126729, 0.7151522, 0.0721750],
                        [0.0193339, 0.1191920, 0.9503041]], dtype=np.float32)
_WHITE_D65 = np.array([0.95047, 1.0, 1.08883], dtype=np.float32)
# Lookup table for the sRGB gamma expansion of each 8-bit value.
_LINEAR = np.where(np.arange(256) / 255.0 <= 0.04045, np.arange(256) / 255.0 / 12.92,
                   ((np.arange(256) / 255.0 + 0.055) / 1.055) ** 2.4).astype(np.float32)


def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 sRGB -> (N, 3) float32 CIELAB (L in [0, 100], a*, b* about [-128, 127])."""
    xyz = _LINEAR[rgb] @ _RGB_TO_XYZ.T / _WHITE_D65
    eps, kappa = 216 / 24389, 24389 / 27
    f = np.where(xyz > eps, np.cbrt(xyz), (kappa * xyz + 16) / 116)
    lab = np.empty_like(f)
    lab[:, 0] = 116 * f[:, 1] - 16
    lab[:, 1] = 500 * (f[:, 0] - f[:, 1])
    lab[:, 2] = 200 * (f[:, 1] - f[:, 2])
    return lab


def rgb_to_hsv(rgb: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 -> (N, 3) float32: hue in degrees [0, 360), saturation and value in [0, 1]."""
    c = rgb.astype(np.float32) / 255.0
    mx, mn = c.max(axis=1), c.min(axis=1)
    delta = mx - mn
    safe = np.where(delta > 0, delta, 1.0)
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    hue = np.select([mx == r, mx == g], [((g - b) / safe) % 6, (b - r) / safe + 2],
                    (r - g) / safe + 4) * 60.0
    hue = np.where(delta > 0, hue, 0.0)
    sat = np.where(mx > 0, delta / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([hue % 360.0, sat, mx], axis=1).astype(np.float32)


@dataclass
class ColourRule:
    """Keep a point when every channel lies in its [min, max] range (None = unbounded).

    Defaults: green clay in CIELAB, a* < -5 and b* > -5, as the published reference code.
    HSV channels are h (degrees, a range with min > max wraps through 0), s and v in [0, 1].
    The cell config validates space and channel names (sculpt_core.cell_config).
    """

    space: str = "lab"
    ranges: dict = field(default_factory=lambda: {"a": [None, -5.0], "b": [-5.0, None]})

    def __post_init__(self):
        ColourConfig(self.space, self.ranges).check("colour")

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        values = rgb_to_lab(rgb) if self.space == "lab" else rgb_to_hsv(rgb)
        keep = np.ones(len(rgb), dtype=bool)
        for name, (lo, hi) in self.ranges.items():
            v = values[:, COLOUR_CHANNELS[self.space].index(name)]
            if self.space == "hsv" and name == "h" and lo is not None and hi is not None \
                    and lo > hi:
                keep &= (v >= lo) | (v <= hi)
                continue
            if lo is not None:
                keep &= v >= lo
            if hi is not None:
                keep &= v <= hi
        return keep
