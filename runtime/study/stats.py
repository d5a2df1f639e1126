"""Statistics of studies: Student's t (exact for integer degrees of freedom, no SciPy), the
mean with its confidence interval, the same for percentage changes of a positive quantity
formed on log ratios, seeds needed for a stated precision, Latin hypercubes.
"""
from __future__ import annotations

import math

import numpy as np

from fstdyn.runtime.core.metrics import db_to_pct, pct_to_db

LEVEL = 0.95                                  # confidence level of every interval

#: Intervals from fewer successful seeds than this are flagged (``few_seeds``) and not drawn:
#: with n seeds the 95 % interval rests on a standard deviation of n - 1 degrees of freedom
#: and a t quantile of 12.7 (n = 2), 4.3 (3), 3.2 (4), 2.8 (5): below 5 the interval says more
#: about the quantile than about the spread.
MIN_SEEDS = 5

#: What the statistics of a study's summary mean: 1 arithmetic means of percentage changes,
#: 2 geometric ones (log ratios, back-transformed). Written into summary.json and sweep.json.
STATS_VERSION = 2


# ================================================================================ statistics
def t_cdf(t: float, df: int) -> float:
    """P(T <= t) of Student's t with integer df >= 1: the closed forms of Abramowitz & Stegun
    26.7.3-4 with theta = atan(t / sqrt(df)) (exact up to rounding)."""
    df = int(df)
    if df < 1:
        raise ValueError(f"df must be an integer >= 1, got {df}")
    th = math.atan(abs(t) / math.sqrt(df))
    c2, s = math.cos(th) ** 2, math.sin(th)
    if df % 2:                               # odd: (2/pi) [theta + sin cos (1 + 2/3 c2 + ...)]
        term, total = math.cos(th), 0.0
        if df > 1:
            total = term
            for k in range(1, (df - 3) // 2 + 1):
                term *= c2 * (2 * k) / (2 * k + 1)
                total += term
        a = 2.0 / math.pi * (th + s * total)
    else:                                    # even: sin (1 + 1/2 c2 + 1.3/(2.4) c2^2 + ...)
        term = total = 1.0
        for k in range(1, (df - 2) // 2 + 1):
            term *= c2 * (2 * k - 1) / (2 * k)
            total += term
        a = s * total
    return 0.5 + math.copysign(0.5 * a, t)


def _normal_quantile(p: float) -> float:
    lo, hi = -40.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if 0.5 * (1 + math.erf(mid / math.sqrt(2))) < p else (lo, mid)
    return 0.5 * (lo + hi)


def t_quantile(p: float, df: int) -> float:
    """The p-quantile of Student's t with integer df >= 1 (e.g. t_0.975 = 12.706 for df 1,
    2.228 for df 10): bisection on theta of :func:`t_cdf`; above df = 300 the Cornish-Fisher
    expansion in 1/df (error < 1e-9 there)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must lie in (0, 1), got {p}")
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    df = int(df)
    if df > 300:
        z = _normal_quantile(p)
        g1 = (z ** 3 + z) / 4
        g2 = (5 * z ** 5 + 16 * z ** 3 + 3 * z) / 96
        g3 = (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / 384
        return z + g1 / df + g2 / df ** 2 + g3 / df ** 3
    lo, hi = 0.0, math.pi / 2
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if t_cdf(math.sqrt(df) * math.tan(mid), df) < p else (lo, mid)
    return math.sqrt(df) * math.tan(0.5 * (lo + hi))


def _finite(values) -> np.ndarray:
    return np.asarray([x for x in values if x is not None and np.isfinite(x)], float)


def describe(values, level: float = LEVEL) -> dict:
    """n, mean, std (n - 1), the confidence interval of the mean (Student t) and its half-width;
    non-finite values are left out. With n < 2 the spread and interval are NaN; ``few_seeds``
    is True below :data:`MIN_SEEDS` values.

    >>> describe([1.0, 2.0, 3.0])["ci_high"]          # 2 + 4.303 * 1 / sqrt(3)
    4.484...
    """
    v = _finite(values)
    n = int(v.size)
    out = {"n": n, "mean": float(v.mean()) if n else math.nan, "std": math.nan,
           "ci_low": math.nan, "ci_high": math.nan, "half_width": math.nan,
           "few_seeds": n < MIN_SEEDS}
    if n >= 2:
        s = float(v.std(ddof=1))
        h = t_quantile(0.5 + level / 2, n - 1) * s / math.sqrt(n)
        out.update(std=s, ci_low=out["mean"] - h, ci_high=out["mean"] + h, half_width=h)
    return out


def describe_band(bands_hz) -> dict:
    """Statistics of a band label (a 1/3-octave centre in Hz, e.g. the resonance band): a mean
    of labels means nothing, so ``mean`` is the most frequent band (the lower one on a tie) and
    ``counts`` how many runs gave each band ({"10": 7, "8": 3, ...}); spread and interval are
    NaN; ``few_seeds`` as in :func:`describe`.

    >>> d = describe_band([10.0, 8.0, 10.0])
    >>> d["mean"], d["counts"]
    (10.0, {'10': 2, '8': 1})
    """
    v = _finite(bands_hz)
    values, counts = np.unique(v, return_counts=True)
    order = sorted(zip(values, counts), key=lambda vc: (-vc[1], vc[0]))
    return {"n": int(v.size), "mean": float(order[0][0]) if order else math.nan,
            "std": math.nan, "ci_low": math.nan, "ci_high": math.nan, "half_width": math.nan,
            "counts": {f"{b:g}": int(k) for b, k in order}, "few_seeds": v.size < MIN_SEEDS}


def describe_ratio(pct_changes, level: float = LEVEL) -> dict:
    """Statistics of percentage changes of a positive quantity (F_case / F_ref - 1, in %),
    formed on their log ratios: the mean and the Student-t interval of 20 log10(F_case /
    F_ref) in dB (``mean_dB``, ``std_dB``, ``half_width_dB``), and ``mean``, ``ci_low``,
    ``ci_high`` back-transformed to % (the mean is the geometric mean change). A ratio is
    bounded below by 0 and skewed; on its log the seeds' scatter is near symmetric, and the
    back-transformed interval never crosses -100 %. ``std`` and ``half_width`` (which would
    be symmetric in %) are NaN; ``few_seeds`` as in :func:`describe`.

    >>> d = describe_ratio([-90.0, 50.0])              # a linear interval would reach -900 %
    >>> round(d["mean"], 1), d["ci_low"] > -100.0
    (-61.3, True)
    """
    d = describe(pct_to_db(_finite(pct_changes)), level)
    return {"n": d["n"], "mean": float(db_to_pct(d["mean"])), "std": math.nan,
            "ci_low": float(db_to_pct(d["ci_low"])), "ci_high": float(db_to_pct(d["ci_high"])),
            "half_width": math.nan, "mean_dB": d["mean"], "std_dB": d["std"],
            "half_width_dB": d["half_width"], "few_seeds": d["few_seeds"]}


def seeds_needed(std: float, half_width: float, level: float = LEVEL) -> int | None:
    """The least n >= 2 with t_(n-1) * std / sqrt(n) <= half_width: n ~ (t s / h)^2 with t
    itself depending on n (None when std is not finite)."""
    if not (np.isfinite(std) and half_width > 0):
        return None
    p = 0.5 + level / 2
    n = max(2, math.ceil((_normal_quantile(p) * std / half_width) ** 2))   # t > z: a lower bound
    while t_quantile(p, n - 1) * std / math.sqrt(n) > half_width:
        n += 1
    return n


def latin_hypercube(n: int, d: int, seed: int = 0) -> np.ndarray:
    """n points in [0, 1)^d, one in each of the n equal strata of every dimension (a random
    permutation of the strata per dimension, a uniform position inside each), seeded."""
    rng = np.random.default_rng(seed)
    strata = np.array([rng.permutation(n) for _ in range(d)]).T      # (n, d)
    return (strata + rng.random((n, d))) / n
