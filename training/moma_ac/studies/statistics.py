"""Statistics over seeds: the paper's two-sided Welch t-test, an effect size, t confidence bands for
learning curves, and rliable's IQM (stratified bootstrap) and probability of improvement, the field's
current practice for few seeds (Agarwal et al., 2021)."""
from __future__ import annotations

import contextlib
import warnings

import numpy as np

# rliable's default is 50k; with 3-5 seeds there are few distinct resamples, so a bound sits on a step of a
# discrete distribution: 2k, 5k and 50k reps gave the same bounds or the neighbouring step (the paper study's
# 5 vs 3 seeds: MOMA-TD3's HV low 2.549e6 at 2k and 50k, 2.571e6 at 5k), at a tenth of the time
BOOTSTRAP_REPS = 5_000
# rliable's intervals need seeds to resample: with 2-4 seeds a side the stratified bootstrap has a handful of
# distinct resamples and P(a > b) of 1.00 [1.00, 1.00] from 2 vs 2 seeds says nothing. Intervals are reported
# only where both sides have at least this many seeds (Agarwal et al. use >= 5 runs in their examples).
MIN_SEEDS_FOR_INTERVALS = 5


def welch(a, b) -> dict[str, float]:
    """Two-sided Welch t-test (unequal variances): t, p and the Welch-Satterthwaite degrees of freedom."""
    from scipy import stats

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    with warnings.catch_warnings():  # identical samples (e.g. cardinality 1 everywhere): p is nan, say so in the table
        warnings.simplefilter("ignore", RuntimeWarning)
        res = stats.ttest_ind(a, b, equal_var=False)
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1)) if va + vb > 0 else float("nan")
    return {"t": float(res.statistic), "p": float(res.pvalue), "df": float(df)}


def hedges_g(a, b) -> float:
    """Standardised mean difference (a - b) / pooled std, with Hedges' small-sample correction."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    na, nb = len(a), len(b)
    pooled = np.sqrt(((na - 1) * a.var(ddof=1) + (nb - 1) * b.var(ddof=1)) / (na + nb - 2))
    if not pooled > 0:
        return float("nan")
    return float((a.mean() - b.mean()) / pooled * (1 - 3 / (4 * (na + nb) - 9)))


def mean_band(values: np.ndarray, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Mean over seeds (axis 0) and the half-width of its t confidence interval (0 for one seed)."""
    from scipy import stats

    values = np.asarray(values, dtype=np.float64)
    n = values.shape[0]
    m = values.mean(0)
    if n < 2:
        return m, np.zeros_like(m)
    return m, stats.t.ppf(0.5 + level / 2, n - 1) * values.std(0, ddof=1) / np.sqrt(n)


@contextlib.contextmanager
def _seeded(seed: int):
    """rliable's stratified bootstrap draws its resamples from numpy's global RNG (np.random.choice) whatever
    random_state it is given, so its intervals changed from run to run: seed that RNG for the call and give the
    caller's state back."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def iqm(scores_by_method: dict[str, np.ndarray], reps: int = BOOTSTRAP_REPS, seed: int = 0) -> dict[str, dict]:
    """Interquartile mean over seeds of each method's scores, with a 95% stratified-bootstrap interval
    (rliable). With fewer than 4 seeds nothing is trimmed: the IQM is the mean."""
    from rliable import library as rly, metrics as rmetrics

    scores = {k: np.asarray(v, dtype=np.float64).reshape(-1, 1) for k, v in scores_by_method.items()}
    with _seeded(seed):
        est, ci = rly.get_interval_estimates(scores, lambda x: np.array([rmetrics.aggregate_iqm(x)]), reps=reps)
    return {k: {"iqm": float(est[k][0]), "low": float(ci[k][0, 0]), "high": float(ci[k][1, 0])} for k in scores}


def probability_of_improvement(a, b, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> dict[str, float]:
    """P(a run of `a` scores above a run of `b`) (ties count half), with its 95% stratified-bootstrap interval."""
    from rliable import library as rly, metrics as rmetrics

    pair = (np.asarray(a, dtype=np.float64).reshape(-1, 1), np.asarray(b, dtype=np.float64).reshape(-1, 1))
    with _seeded(seed):
        est, ci = rly.get_interval_estimates({"a,b": pair}, rmetrics.probability_of_improvement, reps=reps)
    low, high = np.ravel(ci["a,b"])
    return {"p_improve": float(est["a,b"]), "low": float(low), "high": float(high)}


def one_sample_over_seeds(seed_means, alternative: str, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> dict:
    """A claim about a mean that each seed measures (e.g. a critic's utility error): the seeds are the
    independent samples, not the samples within a seed. One-sample t-test of the per-seed means against 0
    (`alternative` 'less' or 'greater'), and a percentile bootstrap-over-seeds 95% interval of their mean
    (nan with fewer than 2 seeds; with 2-4 seeds the interval is coarse, and says so by its width)."""
    from scipy import stats

    x = np.asarray(seed_means, dtype=np.float64)
    n = len(x)
    out = {"n_seeds": n, "mean": float(x.mean()) if n else float("nan"),
           "std": float(x.std(ddof=1)) if n > 1 else float("nan"), "p": float("nan"),
           "low": float("nan"), "high": float("nan")}
    if n < 2:
        return out
    with warnings.catch_warnings():  # identical seed means: p is nan, say so
        warnings.simplefilter("ignore", RuntimeWarning)
        out["p"] = float(stats.ttest_1samp(x, 0.0, alternative=alternative).pvalue)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, n, size=(reps, n))].mean(1)
    out["low"], out["high"] = (float(v) for v in np.percentile(means, [2.5, 97.5]))
    return out
