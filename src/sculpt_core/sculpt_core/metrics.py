"""Distances between clouds, in metres, with the definitions of the published reference code.

- chamfer(A, B): mean over A of the nearest distance in B + mean over B of the nearest
  distance in A (distances, not squared).
- emd(A, B): mean matched distance of an exact one-to-one assignment (Hungarian) of
  equal-size clouds; clouds of different sizes are first resampled to the smaller size
  (uniformly without replacement, seeded).
- hausdorff(A, B): directed Hausdorff A->B plus B->A, as the reference sums them;
  hausdorff_max(A, B) is the usual max of the two.
All KD-tree based (scipy cKDTree) and vectorised.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist


def _nn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return cKDTree(b).query(a, k=1)[0]


def chamfer(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(_nn(a, b).mean() + _nn(b, a).mean())


def hausdorff(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(_nn(a, b).max() + _nn(b, a).max())


def hausdorff_max(a, b) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(max(_nn(a, b).max(), _nn(b, a).max()))


def emd(a, b, seed: int = 0) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if len(a) != len(b):
        rng = np.random.default_rng(seed)
        n = min(len(a), len(b))
        a = a[rng.choice(len(a), n, replace=False)] if len(a) > n else a
        b = b[rng.choice(len(b), n, replace=False)] if len(b) > n else b
    cost = cdist(a, b)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def all_metrics(a, b, with_emd: bool = True) -> dict:
    out = {"chamfer": chamfer(a, b), "hausdorff": hausdorff(a, b)}
    if with_emd:
        out["emd"] = emd(a, b)
    return out
