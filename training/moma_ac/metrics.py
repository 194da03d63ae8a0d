"""Multi-objective performance indicators on a coverage set (all objectives maximised).

Pure functions of arrays; caveats:
- `hypervolume` only counts points that dominate the reference point; pymoo works on
  minimisation, so we negate. Exact for any number of objectives (pymoo's HV indicator).
- `sparsity` follows the MORL convention (Xu et al. 2020): mean squared gap between
  neighbours after sorting each objective; 0 for fronts with fewer than two points.
- `expected_utility` uses linear utility and a fixed set of equally spaced weights.
"""
from __future__ import annotations

import numpy as np

from .preferences import equally_spaced

HV_REFERENCE = -1000.0


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Undominated rows of points [n, d] (maximisation), duplicates kept once, input order kept."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2:
        raise ValueError(f"points must be [n, d], got shape {pts.shape}")
    _, first = np.unique(pts, axis=0, return_index=True)
    pts = pts[np.sort(first)]
    geq = (pts[None, :, :] >= pts[:, None, :]).all(-1)  # geq[i, j]: j weakly dominates i
    gt = (pts[None, :, :] > pts[:, None, :]).any(-1)
    dominated = (geq & gt).any(1)
    return pts[~dominated]


def expected_utility(front: np.ndarray, weights: np.ndarray | None = None, n_weights: int = 50) -> float:
    """EUM: mean over weights of max_v w . v on the front."""
    front = np.asarray(front, dtype=np.float64)
    if weights is None:
        weights = equally_spaced(n_weights, front.shape[1])
    return float((np.asarray(weights) @ front.T).max(axis=1).mean())


def hypervolume(front: np.ndarray, ref_point: np.ndarray | float = HV_REFERENCE) -> float:
    from pymoo.indicators.hv import HV

    front = np.asarray(front, dtype=np.float64)
    ref = np.broadcast_to(np.asarray(ref_point, dtype=np.float64), (front.shape[1],))
    inside = front[(front > ref).all(axis=1)]
    if len(inside) == 0:
        return 0.0
    return float(HV(ref_point=-ref)(-inside))


def cardinality(front: np.ndarray) -> int:
    return int(len(pareto_front(front))) if len(front) else 0


def sparsity(front: np.ndarray) -> float:
    front = np.asarray(front, dtype=np.float64)
    if len(front) < 2:
        return 0.0
    gaps = np.diff(np.sort(front, axis=0), axis=0)
    return float((gaps ** 2).sum() / (len(front) - 1))


def all_metrics(front: np.ndarray) -> dict[str, float]:
    front = pareto_front(front)
    return {"eum": expected_utility(front), "hv": hypervolume(front),
            "cardinality": cardinality(front), "sparsity": sparsity(front)}
