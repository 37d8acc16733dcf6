"""Min-max normaliser of action dimensions to [-1, 1], saved with the checkpoint: fitted on the
data (``sculpt-train --normalizer fitted``) or the reference code's hard-coded ranges
(``official``, ``official_normalizer``), which the data must fit (``check_within``).

Yaw is an angle with the gripper's half-turn symmetry: the model sees it as a number in the
half-turn [yaw_cut, yaw_cut + pi). The grasp convention wraps at -pi/2 (the default cut, the
authors' range), which is where Line's demonstrated yaws lie: +89.6 and -89.7 deg are one grasp
but opposite ends of [-1, 1], so a sampler that hedges between them lands in the middle, a
squeeze across the line (measured, docs/eval/levers.md). ``fit`` puts the cut in the middle of
the widest empty arc of the data's yaws instead, so no demonstrated mode straddles it.
"""
from __future__ import annotations

import math

import numpy as np
import torch


POSITION_DIMS = 3                 # x, y, z lead an action row (ACTION_NAMES)
YAW_DIM = 3                       # index of yaw in an action row (ACTION_NAMES)
DEFAULT_YAW_CUT = -math.pi / 2     # the grasp convention's own wrap (conventions.wrap_yaw)


def unwrap_yaw(yaw, cut: float):
    """Yaw (rad, any value; numpy or torch) as the equivalent angle in [cut, cut + pi)."""
    return cut + (yaw - cut) % math.pi


def widest_gap_cut(yaws) -> float:
    """The middle of the widest arc of the half-turn circle that holds none of ``yaws`` (rad):
    the cut that keeps every cluster of demonstrated yaws in one piece."""
    y = np.sort(np.asarray(yaws, np.float64).ravel() % math.pi)
    if y.size == 0:
        return DEFAULT_YAW_CUT
    gaps = np.diff(np.append(y, y[0] + math.pi))
    i = int(np.argmax(gaps))
    return float(unwrap_yaw(y[i] + gaps[i] / 2, DEFAULT_YAW_CUT))


class MinMaxNormalizer:
    CONSTANT_SPAN = 1e-6      # a span at most this is a constant dimension

    def __init__(self, low, high, eps: float = CONSTANT_SPAN, yaw_cut: float = DEFAULT_YAW_CUT):
        self.yaw_cut = float(yaw_cut)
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
    def fit(cls, data, margin: float = 0.0, cut_yaw: bool = False,
            min_position_span: float = 0.0) -> "MinMaxNormalizer":
        """Min-max of ``data`` (rows of actions) padded by ``margin`` of each span; with
        ``cut_yaw`` (rows of >= 4 dims) yaw's cut first goes to the widest empty arc.

        ``min_position_span`` (m): x, y or z ranges narrower than this, but not constant, widen
        to it about their middle. A single-goal data set can vary by only ~1 mm in a position
        (Cone's and Line's grasps are all on the stage axis, up to the centring jitter);
        min-max would scale that jitter, which no cloud predicts, to the full [-1, 1], where
        it weighs on the loss as much as yaw or width."""
        data = np.array(data, np.float64).reshape(-1, np.shape(data)[-1])
        cut = DEFAULT_YAW_CUT
        if cut_yaw and data.shape[1] > YAW_DIM:
            cut = widest_gap_cut(data[:, YAW_DIM])
            data[:, YAW_DIM] = unwrap_yaw(data[:, YAW_DIM], cut)
        low, high = data.min(0), data.max(0)
        pad = (high - low) * margin
        low, high = low - pad, high + pad
        position = np.arange(low.size) < POSITION_DIMS
        widen = position & (high - low > cls.CONSTANT_SPAN) & (high - low < min_position_span)
        mid = (low + high) / 2
        low = np.where(widen, mid - min_position_span / 2, low)
        high = np.where(widen, mid + min_position_span / 2, high)
        return cls(low, high, yaw_cut=cut)

    def yaw_in_cut(self, x):
        """x with its yaw column (if it has one) as the angle in [cut, cut + pi)."""
        if np.shape(x)[-1] <= YAW_DIM:
            return x
        x = x.clone() if isinstance(x, torch.Tensor) else np.array(x, np.float64)
        x[..., YAW_DIM] = unwrap_yaw(x[..., YAW_DIM], self.yaw_cut)
        return x

    def normalize(self, x):
        x = self.yaw_in_cut(x)
        if isinstance(x, torch.Tensor):
            return (x - torch.as_tensor(self.mid, dtype=x.dtype, device=x.device)) * \
                torch.as_tensor(2 / self.span, dtype=x.dtype, device=x.device)
        return (x - self.mid) * (2 / self.span)

    def denormalize(self, y):
        """Back to actions; yaw in the grasp convention (wrapped to [-pi/2, pi/2))."""
        if isinstance(y, torch.Tensor):
            out = y * torch.as_tensor(self.out_scale, dtype=y.dtype, device=y.device) + \
                torch.as_tensor(self.mid, dtype=y.dtype, device=y.device)
        else:
            out = np.asarray(y) * self.out_scale + self.mid
        if np.shape(out)[-1] > YAW_DIM:
            out[..., YAW_DIM] = unwrap_yaw(out[..., YAW_DIM], DEFAULT_YAW_CUT)
        return out

    def to_dict(self) -> dict:
        return {"low": self.low.tolist(), "high": self.high.tolist(), "yaw_cut": self.yaw_cut}

    @classmethod
    def from_dict(cls, d: dict) -> "MinMaxNormalizer":
        # Checkpoints from before the cut was fitted used the convention's own wrap.
        return cls(d["low"], d["high"], yaw_cut=d.get("yaw_cut", DEFAULT_YAW_CUT))


# The authors' fixed action ranges (SculptDiff's dataset.py, ``_normalize_action``, the
# uncentred variant their hardware experiments use: a_mins5d / a_maxs5d), in our convention:
# x, y, z in metres (robot base frame), width in metres, stop flag. They normalise rz, the hand's
# rotation from home, linearly over [-90, 90] deg: home (rz = 0) in the middle of [-1, 1], the
# ends at the wrist's +-90 deg. Our closing yaw is rz + 90 deg, so the same ranges are the yaw's
# half-turn [0, pi) with its cut at 0 (rz = -90 deg): a yaw normalises to exactly rz / 90 deg.
# (The convention's own cut at -pi/2 would put home at both ends.)
ACTION_NAMES = ("x", "y", "z", "yaw", "width", "stop flag")
OFFICIAL_YAW_CUT = 0.0
OFFICIAL_LOW = (0.56, -0.062, 0.125, 0.0, 0.005, -1.0)
OFFICIAL_HIGH = (0.70, 0.062, 0.165, math.pi, 0.05, 1.0)


def official_normalizer() -> MinMaxNormalizer:
    return MinMaxNormalizer(OFFICIAL_LOW, OFFICIAL_HIGH, yaw_cut=OFFICIAL_YAW_CUT)


def check_within(normalizer: MinMaxNormalizer, actions, what: str = "the data",
                 tolerance: float = 1e-9) -> None:
    """Raise ValueError naming the first action dimension whose values leave the normaliser's
    range (they would normalise outside [-1, 1], which the clipped sampler never returns)."""
    rows = normalizer.yaw_in_cut(np.asarray(actions, np.float64).reshape(-1, np.shape(actions)[-1]))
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
    rows = normalizer.yaw_in_cut(np.asarray(actions, np.float64).reshape(-1, np.shape(actions)[-1]))
    dims = rows.shape[1]
    outside = (rows < normalizer.low[:dims] - tolerance) | \
        (rows > normalizer.high[:dims] + tolerance)
    return float(outside.any(axis=1).mean()) if len(rows) else 0.0
