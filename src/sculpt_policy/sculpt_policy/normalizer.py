"""Min-max normaliser of action dimensions to [-1, 1], fitted on the data and saved with the
checkpoint (the reference code hard-codes its ranges)."""
from __future__ import annotations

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
