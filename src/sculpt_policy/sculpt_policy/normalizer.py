"""Min-max normaliser of action dimensions to [-1, 1], saved with the checkpoint: fitted on the
data (``sculpt-train --normalizer fitted``) or the reference code's hard-coded ranges
(``official``, ``official_normalizer``), which the data must fit (``check_within``)."""
from __future__ import annotations

import math

import numpy as np
import torch


class MinMaxNormalizer:
    def __init__(self, low, high, eps: float = 1e-6):
        self.low = np.asarray(low, np.float64)
        self.high = np.asarray(high, np.float64)
        # A constant dimension (e.g. one z for every grasp of a single-goal data set) normalises
        # to 0 and denormalises to exactly that constant: the model cannot learn anything there,
        # and its sampling error must not come back as metres.
        varies = self.high - self.low > eps
        self.span = np.where(varies, self.high - self.low, 2.0)
        self.mid = np.where(varies, (self.high + self.low) / 2, self.low)
        self.out_scale = np.where(varies, self.span / 2, 0.0)

    @classmethod
    def fit(cls, data, margin: float = 0.0) -> "MinMaxNormalizer":
        data = np.asarray(data, np.float64).reshape(-1, np.shape(data)[-1])
        low, high = data.min(0), data.max(0)
        pad = (high - low) * margin
        return cls(low - pad, high + pad)

    def normalize(self, x):
        if isinstance(x, torch.Tensor):
            return (x - torch.as_tensor(self.mid, dtype=x.dtype, device=x.device)) * \
                torch.as_tensor(2 / self.span, dtype=x.dtype, device=x.device)
        return (np.asarray(x) - self.mid) * (2 / self.span)

    def denormalize(self, y):
        if isinstance(y, torch.Tensor):
            return y * torch.as_tensor(self.out_scale, dtype=y.dtype, device=y.device) + \
                torch.as_tensor(self.mid, dtype=y.dtype, device=y.device)
        return np.asarray(y) * self.out_scale + self.mid

    def to_dict(self) -> dict:
        return {"low": self.low.tolist(), "high": self.high.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "MinMaxNormalizer":
        return cls(d["low"], d["high"])


# The authors' fixed action ranges (SculptDiff's dataset.py, ``_normalize_action``, the
# uncentred variant their hardware experiments use: a_mins5d / a_maxs5d), in our convention:
# x, y, z in metres (robot base frame), rz in [-90, 90] deg becomes the closing-axis yaw
# rz + 90 deg wrapped, i.e. the whole half-turn [-pi/2, pi/2], width in metres, stop flag.
ACTION_NAMES = ("x", "y", "z", "yaw", "width", "stop flag")
OFFICIAL_LOW = (0.56, -0.062, 0.125, -math.pi / 2, 0.005, -1.0)
OFFICIAL_HIGH = (0.70, 0.062, 0.165, math.pi / 2, 0.05, 1.0)


def official_normalizer() -> MinMaxNormalizer:
    return MinMaxNormalizer(OFFICIAL_LOW, OFFICIAL_HIGH)


def check_within(normalizer: MinMaxNormalizer, actions, what: str = "the data",
                 tolerance: float = 1e-9) -> None:
    """Raise ValueError naming the first action dimension whose values leave the normaliser's
    range (they would normalise outside [-1, 1], which the clipped sampler never returns)."""
    rows = np.asarray(actions, np.float64).reshape(-1, np.shape(actions)[-1])
    dims = rows.shape[1]
    low, high = normalizer.low[:dims], normalizer.high[:dims]
    outside = (rows < low - tolerance) | (rows > high + tolerance)
    for d in range(dims):
        if outside[:, d].any():
            name = ACTION_NAMES[d] if d < len(ACTION_NAMES) else str(d)
            raise ValueError(
                f"action dimension {d} ({name}): {what} spans [{rows[:, d].min():.6g}, "
                f"{rows[:, d].max():.6g}] ({int(outside[:, d].sum())} of {len(rows)} values "
                f"outside), the normaliser's range is [{low[d]:.6g}, {high[d]:.6g}]")


def fraction_outside(normalizer: MinMaxNormalizer, actions, tolerance: float = 1e-9) -> float:
    rows = np.asarray(actions, np.float64).reshape(-1, np.shape(actions)[-1])
    dims = rows.shape[1]
    outside = (rows < normalizer.low[:dims] - tolerance) | \
        (rows > normalizer.high[:dims] + tolerance)
    return float(outside.any(axis=1).mean()) if len(rows) else 0.0
