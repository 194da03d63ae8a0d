"""Preference vectors omega on the probability simplex."""
from __future__ import annotations

import numpy as np

from moma_ac.util.errors import MomaError


def sample_simplex(rng: np.random.Generator, n_objectives: int, size: int | None = None,
                   alpha: tuple[int, ...] = (), uniform: float = 0.0) -> np.ndarray:
    """Dirichlet(alpha) on the simplex, uniform (alpha = 1, ..., 1) when alpha is empty; float32, [d] or [size, d].
    uniform > 0: each draw is uniform instead with that probability (the mixture trains the extremes, where a
    Dirichlet with every alpha > 1 has zero density). uniform = 0 draws exactly what it drew before it existed."""
    w = rng.dirichlet(np.asarray(alpha or np.ones(n_objectives), dtype=np.float64), size=size)
    if uniform > 0:
        flat = rng.dirichlet(np.ones(n_objectives), size=size)
        pick = rng.random(size) < uniform
        w = np.where(np.asarray(pick)[..., None] if size is not None else pick, flat, w)
    return w.astype(np.float32)


def check_alpha(alpha: tuple[int, ...], n_objectives: int, uniform: float = 0.0) -> None:
    """A training preference prior: empty (uniform) or one positive integer per objective, mixed with the uniform
    prior at a fraction in [0, 1) that needs a prior to mix with."""
    if alpha and (len(alpha) != n_objectives or any(int(a) != a or a < 1 for a in alpha)):
        raise MomaError(f"preference_alpha needs {n_objectives} positive integers (one per objective), got {list(alpha)}")
    if not 0 <= uniform < 1:
        raise MomaError(f"preference_uniform is a fraction in [0, 1), got {uniform}")
    if uniform > 0 and not alpha:
        raise MomaError("preference_uniform mixes the uniform prior into --preference-alpha's: give preference_alpha too")


def equally_spaced(n: int, n_objectives: int) -> np.ndarray:
    """n equally spaced preferences on the simplex, [n, d] float64.

    d = 2: (t, 1 - t) for t = linspace(1, 0, n), the extremes included. d > 2: pymoo's
    Riesz-energy directions, which give exactly n well-spread points for any n (Das-Dennis
    cannot hit arbitrary counts such as 100 in 3-D); seeded, so the same n always gives the same set.
    """
    if n < 1 or n_objectives < 1:
        raise MomaError(f"need n >= 1 and n_objectives >= 1, got n={n}, n_objectives={n_objectives}")
    if n_objectives == 1:
        return np.ones((n, 1))
    if n_objectives == 2:
        t = np.linspace(1.0, 0.0, n) if n > 1 else np.array([0.5])
        return np.stack([t, 1.0 - t], axis=1)
    from pymoo.util.ref_dirs import get_reference_directions

    w = get_reference_directions("energy", n_objectives, n, seed=1)
    w = np.clip(w, 0.0, None)
    return w / w.sum(axis=1, keepdims=True)


SIMPLEX_ATOL = 1e-5  # |sum(omega) - 1| allowed: float32 round-off of a point of the simplex (d * 6e-8), not a typo


def _fmt(w: np.ndarray) -> list:
    return [round(float(x), 6) for x in w]


def validate(omega, n_objectives: int) -> np.ndarray:
    """The one rule for a preference omega, on every path (AgentPolicy.__call__, OnnxAgent, the policy node, the
    sim, moma-pref, moma-dashboard, moma-stack --preference): n_objectives finite values >= 0 that sum to 1
    (within SIMPLEX_ATOL, float32 round-off). An omega off the simplex ([0.8, 0.8], [2, 6]) is refused, never
    normalised: what an agent acts with is what was asked for. Returns omega as given, float64 (the same shape:
    [d], or [B, d] checked row by row); raises MomaError naming the problem (one line; a batch names the row)."""
    w = np.asarray(omega, dtype=np.float64)
    if w.ndim > 2:
        raise MomaError(f"preference has shape {list(w.shape)}: give [{n_objectives}] values or [B, {n_objectives}] rows")
    rows = w if w.ndim == 2 else w.reshape(1, -1)
    if rows.shape[1] == n_objectives and np.isfinite(rows).all() and (rows >= 0).all() \
            and (np.abs(rows.sum(axis=1) - 1.0) <= SIMPLEX_ATOL).all():  # the common case, vectorised
        return w if w.ndim == 2 else rows[0]
    for k, row in enumerate(rows):
        problem = _problem(row, n_objectives)
        if problem:
            raise MomaError(f"{'' if w.ndim < 2 else f'row {k}: '}preference {_fmt(row)} {problem}")
    raise AssertionError("unreachable: some row failed the vectorised check")


def _problem(w: np.ndarray, n_objectives: int) -> str:
    """Why w [k] is not an omega of n_objectives ('' if it is)."""
    if w.shape[0] != n_objectives:
        return f"has {w.shape[0]} values, expected {n_objectives}"
    if not np.all(np.isfinite(w)):
        return "has NaN or inf values"
    if np.any(w < 0):
        return "has negative values"
    total = float(w.sum())
    if not total > 0:
        return "sums to zero, not 1 (omega is a point of the simplex)"
    if abs(total - 1.0) > SIMPLEX_ATOL:
        return f"sums to {total:.6g}, not 1 (omega is a point of the simplex; {_fmt(w / total)} has these proportions)"
    return ""


def check_region(omega: np.ndarray, low, high) -> None:
    """A deployment's allowed region of the simplex (e.g. the omegas a policy was trained and checked on):
    low[i] <= omega[i] <= high[i] for every objective (one value = every objective)."""
    lo = np.broadcast_to(np.asarray(low, dtype=np.float64), omega.shape)
    hi = np.broadcast_to(np.asarray(high, dtype=np.float64), omega.shape)
    if np.any(omega < lo - SIMPLEX_ATOL) or np.any(omega > hi + SIMPLEX_ATOL):  # validate's round-off allowance
        raise MomaError(f"omega {np.round(omega, 4).tolist()} is outside the allowed region "
                        f"(omega_min {lo.tolist()}, omega_max {hi.tolist()})")


def check_region_bounds(low, high, n_objectives: int) -> None:
    """omega_min / omega_max: 1 or d values each, 0 <= min <= max <= 1, and some omega inside."""
    for name, v in (("omega_min", low), ("omega_max", high)):
        if len(v) not in (1, n_objectives) or not all(0.0 <= float(x) <= 1.0 for x in v):
            raise MomaError(f"{name}: give 1 or {n_objectives} values in [0, 1], got {list(v)}")
    lo = np.broadcast_to(np.asarray(low, dtype=np.float64), (n_objectives,))
    hi = np.broadcast_to(np.asarray(high, dtype=np.float64), (n_objectives,))
    if np.any(lo > hi) or lo.sum() > 1 + 1e-9 or hi.sum() < 1 - 1e-9:
        raise MomaError(f"omega_min {lo.tolist()} / omega_max {hi.tolist()}: no omega on the simplex lies between them")


def ramp(start, end, seconds: float, rate_hz: float) -> np.ndarray:
    """[k, d]: omegas from `start` (excluded) to `end` (included, exact) along the straight line, one per
    1 / rate_hz seconds: the line stays on the simplex, each point a valid omega."""
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    k = max(1, int(np.ceil(seconds * rate_hz)))
    t = np.arange(1, k + 1)[:, None] / k
    return (1 - t) * start + t * end
