"""Multi-objective performance indicators on a coverage set (all objectives maximised).

Pure functions of arrays; caveats:
- `hypervolume` only counts points that dominate the reference point; pymoo works on
  minimisation, so we negate. Exact for any number of objectives (pymoo's HV indicator).
- `sparsity` follows the MORL convention (Xu et al. 2020): mean squared gap between
  neighbours after sorting each objective; 0 for fronts with fewer than two points.
- `eum` is the paper's EUM: (1/n) sum_i omega_i . V^{pi(., omega_i)}, the utility of the policy
  *conditioned on* each of n = 50 equally spaced omegas (its own return there, not the best on the front).
- `expected_utility` is the coverage set's expected utility EU_cs (morl-baselines' `expected_utility`):
  the mean over the same omegas of the best omega . v on the front. The front comes from the 100
  coverage-set omegas, the EUM returns from the 50 others, so EUM can exceed EU_cs slightly (it cannot
  when the 50 returns are front candidates too).
- `consistency_gap` = EU_cs - EUM: the utility the conditioned policy gives up, on average over the omegas,
  against the best front point for each (0: every omega gets the best front point for itself; > 0: it falls
  short). It reads the same whatever the utilities' signs, and is defined wherever both are.
- `eu_cs_debiased` (moma-eval --debiased): EU_cs with each omega's front point chosen on the selection
  protocol's starts and valued on the evaluation's own (the max over 100 noisy means overstates the front where
  episodes vary: Walker2d-2x3 by 16%); `consistency_debiased` = EUM / it, by consistency's sign rule.
- `consistency` = EUM / EU_cs where EU_cs > 0, else nan: the share of what its own coverage set offers that the
  conditioned policy delivers (1.0: as good as its front; below 1 it falls short, below 0 it delivers a negative
  utility). A ratio reads that way only over a positive denominator: with EU_cs < 0 it turns over (eum -9.5,
  eu_cs -1: 9.5, the worse the policy the larger) and at 0 it says nothing, so there only the gap is reported.
"""
from __future__ import annotations

import numpy as np

from moma_ac.deploy.omega import equally_spaced

HV_REFERENCE = -1000.0
UTILITY_WEIGHTS = 50  # the paper's n in EUM (and the omegas EU_cs averages over)
NAMES = ("eum", "eu_cs", "consistency", "consistency_gap", "hv", "cardinality", "sparsity")  # every place that shows metrics
DERIVED = ("consistency", "consistency_gap")  # functions of eum and eu_cs (derived_metrics)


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


def eum(weights: np.ndarray, returns: np.ndarray) -> float:
    """The paper's EUM: mean over i of weights[i] . returns[i], where returns[i] is the mean return of the
    policy conditioned on weights[i] (linear utility U(v, w) = w . v)."""
    weights, returns = np.asarray(weights, dtype=np.float64), np.asarray(returns, dtype=np.float64)
    if weights.shape != returns.shape or weights.ndim != 2 or len(weights) == 0:
        raise ValueError(f"eum needs weights and returns of the same shape [n >= 1, d], got {weights.shape}, {returns.shape}")
    return float(np.einsum("nd,nd->n", weights, returns).mean())


def expected_utility(front: np.ndarray, weights: np.ndarray | None = None, n_weights: int = UTILITY_WEIGHTS) -> float:
    """EU_cs: mean over weights of max_v w . v on the front (the coverage set's expected utility)."""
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


def consistency(eum_value: float, eu_cs: float) -> float:
    """EUM / EU_cs where EU_cs > 0; nan where EU_cs <= 0 (or either is nan): a ratio over a negative EU_cs
    grows as the policy gets worse, over 0 it says nothing. `consistency_gap` is defined there too."""
    eum_value, eu_cs = float(eum_value), float(eu_cs)
    return eum_value / eu_cs if eu_cs > 0 else float("nan")


def consistency_gap(eum_value: float, eu_cs: float) -> float:
    """EU_cs - EUM: the mean utility the conditioned policy gives up against its own front (0 = none), for any
    sign of the utilities (nan where either is nan)."""
    return float(eu_cs) - float(eum_value)


def chosen_utility(utility_weights: np.ndarray, chosen_on: np.ndarray, measured: np.ndarray) -> float:
    """Mean over the omegas u of u . measured[k*], k* = argmax_k u . chosen_on[k]: the coverage set's expected
    utility when each omega's point is picked on one set of episodes (chosen_on [W, d]) and scored on another
    (measured [W, d], the same W coverage omegas). chosen_on = measured is expected_utility over the rows."""
    u = np.asarray(utility_weights, dtype=np.float64)
    best = np.argmax(u @ np.asarray(chosen_on, dtype=np.float64).T, axis=1)
    return float(np.einsum("ud,ud->u", u, np.asarray(measured, dtype=np.float64)[best]).mean())


DEBIASED = ("eu_cs_debiased", "consistency_debiased")  # moma-eval --debiased only (not in NAMES: records without it)


def debiased(eum_value: float, utility_weights: np.ndarray, chosen_on: np.ndarray, measured: np.ndarray) -> dict:
    """eu_cs_debiased: EU_cs with each utility omega's coverage-set point chosen on the selection starts'
    returns (chosen_on) and valued by its returns on the evaluation's own starts (measured): the max over W noisy
    means (eu_cs, biased upwards where episodes vary) replaced by one independent measurement of the point the max
    picked. consistency_debiased = eum / eu_cs_debiased by consistency's sign rule (nan where it is <= 0)."""
    cs = chosen_utility(utility_weights, chosen_on, measured) if len(utility_weights) else float("nan")
    return {"eu_cs_debiased": cs, "consistency_debiased": consistency(eum_value, cs)}


def derived_metrics(m: dict) -> dict:
    """`m` with consistency and consistency_gap (re)computed from its eum and eu_cs: a record written before
    the gap existed, or with the former consistency (eum / eu_cs for any sign), reads as a new one. Returned
    unchanged without eum or eu_cs."""
    if m.get("eum") is None or m.get("eu_cs") is None:
        return m
    return {**m, "consistency": consistency(m["eum"], m["eu_cs"]), "consistency_gap": consistency_gap(m["eum"], m["eu_cs"])}


def all_metrics(front: np.ndarray, utility_weights: np.ndarray, utility_returns: np.ndarray) -> dict[str, float]:
    """Every metric of NAMES. front: the coverage set (dominated rows are dropped here); utility_weights /
    utility_returns: the EUM omegas and the conditioned policy's mean return at each (EU_cs uses the same omegas)."""
    front = pareto_front(front)
    if len(utility_weights) == 0:  # no EUM set (e.g. one outer-loop member at its own fixed omega)
        u, cs = float("nan"), expected_utility(front)
    else:
        u, cs = eum(utility_weights, utility_returns), expected_utility(front, weights=utility_weights)
    return {"eum": u, "eu_cs": cs, "consistency": consistency(u, cs), "consistency_gap": consistency_gap(u, cs),
            "hv": hypervolume(front),
            "cardinality": cardinality(front), "sparsity": sparsity(front)}


def summary_line(m: dict) -> str:
    """One line with every metric, the names as stored (for the CLIs' output); consistency and its gap derived
    from eum and eu_cs (derived_metrics), so an older record prints as a new one."""
    m = derived_metrics(m)
    line = (f"eum={m['eum']:.2f} eu_cs={m['eu_cs']:.2f} consistency={m['consistency']:.3f} "
            f"consistency_gap={m['consistency_gap']:.2f} hv={m['hv']:.4g} "
            f"cardinality={m['cardinality']} sparsity={m['sparsity']:.4g}")
    if m.get("eu_cs_debiased") is not None:  # moma-eval --debiased
        line += f" eu_cs_debiased={m['eu_cs_debiased']:.2f} consistency_debiased={m['consistency_debiased']:.3f}"
    return line
