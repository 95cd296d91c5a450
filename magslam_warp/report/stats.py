"""Statistics of a sweep, in plain NumPy and the standard library (no SciPy).

- :func:`wilson_interval`: score interval of one binomial proportion.
- :func:`mcnemar_exact`: exact two-sided McNemar test on the discordant pairs of a paired design.
- :func:`newcombe_paired_ci` / :func:`wald_paired_ci`: interval of a difference of two paired
  proportions; :func:`paired_comparison` wraps both for two boolean outcome vectors.
- :func:`kaplan_meier`: survival curve of a time-to-event with right censoring and a Greenwood
  band; :func:`logrank_test` compares two such curves.
- :func:`median_iqr`: median and quartiles that tolerate empty input.

Every function is pure: counts and arrays in, numbers out. An empty sample gives NaN, never an
exception, so that a report can show "no data" for a cell of a table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from statistics import NormalDist

import numpy as np


def normal_quantile(confidence: float) -> float:
    """Two-sided standard-normal critical value: z with P(|Z| <= z) = confidence (1.96 for 0.95)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (no continuity correction).

    The interval is the set of p whose score test |p_hat - p| <= z sqrt(p (1 - p) / n) does not
    reject; unlike the Wald interval it stays inside [0, 1] and is not degenerate at 0 or n.

    Args:
        successes: Number of successes, 0 <= successes <= n.
        n: Number of trials.
        confidence: Two-sided confidence level.

    Returns:
        (low, high). For n = 0 nothing is known and the interval is (0, 1).
    """
    successes, n = int(successes), int(n)
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return (0.0, 1.0)
    z = normal_quantile(confidence)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return (low, high)


def mcnemar_exact(b: int, c: int) -> float:
    """Exact two-sided McNemar test: binomial test of b against Binomial(b + c, 1/2).

    ``p = min(1, 2 * sum_{i <= min(b, c)} C(b + c, i) / 2^(b + c))``, computed in exact rational
    arithmetic so that it is right for any number of pairs.

    Args:
        b: Pairs where only the first condition succeeded.
        c: Pairs where only the second condition succeeded.

    Returns:
        The p-value; 1.0 when there are no discordant pairs.
    """
    b, c = int(b), int(c)
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got b={b}, c={c}")
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1))
    return float(min(Fraction(1), Fraction(2 * tail, 2 ** n)))


def _phi_newcombe(a: int, b: int, c: int, d: int) -> float:
    """Newcombe's (1998) estimate of the correlation of the two margins, with his correction.

    phi = C / sqrt((a+b)(c+d)(a+c)(b+d)) where C = ad - bc - n/2 if ad - bc > n/2, 0 if
    0 <= ad - bc <= n/2, and ad - bc if ad - bc < 0; phi = 0 when a margin is empty.
    """
    n = a + b + c + d
    prod = (a + b) * (c + d) * (a + c) * (b + d)
    if prod == 0:
        return 0.0
    cross = a * d - b * c
    if cross > n / 2:
        num = cross - n / 2
    elif cross >= 0:
        num = 0.0
    else:
        num = float(cross)
    return num / math.sqrt(prod)


def newcombe_paired_ci(a: int, b: int, c: int, d: int, confidence: float = 0.95) -> tuple[float, float, float]:
    """Newcombe's method 10 interval for a difference of paired proportions.

    Table (Newcombe's notation): ``a`` both succeed, ``b`` only condition 1 succeeds, ``c`` only
    condition 2 succeeds, ``d`` neither; n = a + b + c + d. The difference is
    theta = p1 - p2 = (b - c) / n with p1 = (a + b) / n, p2 = (a + c) / n. With Wilson intervals
    (l1, u1) of p1 and (l2, u2) of p2 and the margin correlation phi (:func:`_phi_newcombe`)::

        L = theta - sqrt((p1 - l1)^2 - 2 phi (p1 - l1)(u2 - p2) + (u2 - p2)^2)
        U = theta + sqrt((u1 - p1)^2 - 2 phi (u1 - p1)(p2 - l2) + (p2 - l2)^2)

    Reference: R. G. Newcombe, "Improved confidence intervals for the difference between binomial
    proportions based on paired data", Statistics in Medicine 17 (1998) 2635-2650, method 10.
    Checked against Fagerland, Lydersen & Laake's published example (59, 6, 16, 80) ->
    -0.0621 (-0.1186, -0.0046).

    Returns:
        (theta, low, high); all NaN when n = 0.
    """
    a, b, c, d = (int(v) for v in (a, b, c, d))
    if min(a, b, c, d) < 0:
        raise ValueError(f"cell counts must be >= 0, got {(a, b, c, d)}")
    n = a + b + c + d
    if n == 0:
        return (math.nan, math.nan, math.nan)
    p1, p2 = (a + b) / n, (a + c) / n
    theta = p1 - p2
    l1, u1 = wilson_interval(a + b, n, confidence)
    l2, u2 = wilson_interval(a + c, n, confidence)
    phi = _phi_newcombe(a, b, c, d)
    dl = (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2
    du = (u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2
    low = theta - math.sqrt(max(dl, 0.0))
    high = theta + math.sqrt(max(du, 0.0))
    return (theta, max(-1.0, low), min(1.0, high))


def wald_paired_ci(a: int, b: int, c: int, d: int, confidence: float = 0.95) -> tuple[float, float, float]:
    """Wald interval of theta = (b - c) / n for paired proportions (a cross-check; poor for small n).

    ``se = sqrt((b + c) - (b - c)^2 / n) / n``; returns (theta, low, high), NaN when n = 0.
    """
    a, b, c, d = (int(v) for v in (a, b, c, d))
    n = a + b + c + d
    if n == 0:
        return (math.nan, math.nan, math.nan)
    theta = (b - c) / n
    se = math.sqrt(max((b + c) - (b - c) ** 2 / n, 0.0)) / n
    z = normal_quantile(confidence)
    return (theta, max(-1.0, theta - z * se), min(1.0, theta + z * se))


@dataclass(frozen=True)
class PairedComparison:
    """Paired comparison of a baseline condition against a new one on the same trials.

    Attributes:
        n: Number of pairs.
        both: Pairs where both succeed.
        b: Pairs where only the baseline succeeds.
        c: Pairs where only the new condition succeeds.
        neither: Pairs where both fail.
        p_value: Exact two-sided McNemar p-value on (b, c).
        difference: Success rate of the new condition minus the baseline's, (c - b) / n.
        low: Lower end of Newcombe's method 10 interval of the difference.
        high: Upper end of it.
        wald_low: Lower end of the Wald interval (a cross-check).
        wald_high: Upper end of the Wald interval.
        confidence: Confidence level of the intervals.
    """

    n: int
    both: int
    b: int
    c: int
    neither: int
    p_value: float
    difference: float
    low: float
    high: float
    wald_low: float
    wald_high: float
    confidence: float


def paired_comparison(baseline, new, confidence: float = 0.95) -> PairedComparison:
    """Compare two boolean outcome vectors of the same trials (element i of both is one pair).

    Args:
        baseline: Success of the baseline condition per pair (e.g. laser only), shape (n,).
        new: Success of the new condition per pair (e.g. laser + magnetic), shape (n,).
        confidence: Confidence level of the difference's interval.

    Returns:
        The counts, McNemar p-value and the difference new - baseline with its intervals.
    """
    base = np.asarray(baseline, dtype=bool).ravel()
    other = np.asarray(new, dtype=bool).ravel()
    if base.shape != other.shape:
        raise ValueError(f"paired outcomes differ in length: {base.size} vs {other.size}")
    both = int(np.sum(base & other))
    only_base = int(np.sum(base & ~other))
    only_new = int(np.sum(~base & other))
    neither = int(np.sum(~base & ~other))
    # Newcombe's condition 1 is the new condition, so his b is our c.
    theta, low, high = newcombe_paired_ci(both, only_new, only_base, neither, confidence)
    _, wlow, whigh = wald_paired_ci(both, only_new, only_base, neither, confidence)
    return PairedComparison(n=int(base.size), both=both, b=only_base, c=only_new, neither=neither,
                            p_value=mcnemar_exact(only_base, only_new), difference=theta,
                            low=low, high=high, wald_low=wlow, wald_high=whigh, confidence=confidence)


def finite_values(values) -> np.ndarray:
    """The finite numbers of an iterable as float64 (None, NaN and inf dropped)."""
    flat = np.asarray(values if values is not None else [], dtype=object).ravel()
    arr = np.array([math.nan if v is None else float(v) for v in flat], dtype=np.float64)
    return arr[np.isfinite(arr)]


def median_iqr(values) -> tuple[float, float, float]:
    """Median and quartiles (linear interpolation) of the finite values; NaN for none.

    Args:
        values: Any iterable of numbers; None and NaN entries are ignored.

    Returns:
        (median, q25, q75).
    """
    arr = finite_values(values)
    if arr.size == 0:
        return (math.nan, math.nan, math.nan)
    q25, med, q75 = np.percentile(arr, [25.0, 50.0, 75.0])
    return (float(med), float(q25), float(q75))


@dataclass(frozen=True)
class KaplanMeier:
    """Kaplan-Meier estimate of a survival function S(t) = P(T > t).

    The arrays hold one entry per distinct event time, in increasing order; S is a right-
    continuous step function equal to 1 before the first entry.

    Attributes:
        time: Distinct times at which at least one event happened, shape (k,).
        survival: S just after each time, shape (k,).
        low: Lower end of the pointwise Greenwood band, shape (k,) (NaN where undefined).
        high: Upper end of the band, shape (k,).
        at_risk: Subjects still at risk just before each time, shape (k,).
        events: Events at each time, shape (k,).
        n: Subjects in the sample.
        event_count: Events in the sample.
        censored_times: Times of the censored subjects (for tick marks), sorted.
        confidence: Confidence level of the band.
        band: ``"plain"`` or ``"loglog"``.
    """

    time: np.ndarray
    survival: np.ndarray
    low: np.ndarray
    high: np.ndarray
    at_risk: np.ndarray
    events: np.ndarray
    n: int
    event_count: int
    censored_times: np.ndarray
    confidence: float
    band: str

    def at(self, t) -> np.ndarray:
        """S(t) at the given times (1 before the first event)."""
        idx = np.searchsorted(self.time, np.asarray(t, dtype=np.float64), side="right")
        return np.concatenate([[1.0], self.survival])[idx]

    def quantile(self, q: float) -> float:
        """Smallest event time t with S(t) <= 1 - q (q = 0.5: the median); NaN if never reached."""
        hit = np.flatnonzero(self.survival <= 1.0 - q + 1e-12)
        return float(self.time[hit[0]]) if hit.size else math.nan

    @property
    def median(self) -> float:
        """Median time to event; NaN when S never falls to 0.5 (too much censoring)."""
        return self.quantile(0.5)


def kaplan_meier(times, events, confidence: float = 0.95, band: str = "loglog") -> KaplanMeier:
    """Kaplan-Meier survival curve with right censoring and a Greenwood confidence band.

    At a time with both events and censorings, the events are taken first (the censored
    subjects were still at risk). Greenwood's variance is
    ``Var S(t) = S(t)^2 sum_{t_i <= t} d_i / (n_i (n_i - d_i))``. The ``"plain"`` band is
    S +- z sd clipped to [0, 1]; the ``"loglog"`` band (default, stays inside (0, 1) and behaves
    better in the tails) is ``S^exp(+-z sd_ll)`` with ``sd_ll = sqrt(sum ...) / |log S|``. The band
    is (1, 1) before any event and NaN once S reaches 0.

    Args:
        times: Event or censoring time per subject, shape (n,).
        events: True where the subject had the event at its time, False where it was censored
            then (e.g. a run that never relocalized, censored at its budget), shape (n,).
        confidence: Confidence level of the band.
        band: ``"loglog"`` or ``"plain"``.

    Returns:
        The curve; with n = 0 all arrays are empty and the median is NaN.
    """
    if band not in ("plain", "loglog"):
        raise ValueError(f"band must be 'plain' or 'loglog', got {band!r}")
    t = np.asarray(times, dtype=np.float64).ravel()
    e = np.asarray(events, dtype=bool).ravel()
    if t.shape != e.shape:
        raise ValueError(f"times and events differ in length: {t.size} vs {e.size}")
    if np.any(~np.isfinite(t)):
        raise ValueError("times must be finite (censor a subject that never had the event)")
    z = normal_quantile(confidence)
    uniq = np.unique(t[e])
    at_risk = np.array([np.sum(t >= u) for u in uniq], dtype=np.int64)
    d = np.array([np.sum((t == u) & e) for u in uniq], dtype=np.int64)
    surv = np.cumprod(1.0 - d / np.maximum(at_risk, 1)) if uniq.size else np.zeros(0)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(at_risk > d, d / (at_risk * (at_risk - d)).astype(np.float64), np.inf)
        green = np.cumsum(terms)
        if band == "plain":
            sd = surv * np.sqrt(green)
            low, high = np.clip(surv - z * sd, 0.0, 1.0), np.clip(surv + z * sd, 0.0, 1.0)
        else:
            sd_ll = np.sqrt(green) / np.abs(np.log(surv))
            low, high = surv ** np.exp(z * sd_ll), surv ** np.exp(-z * sd_ll)
    one = surv >= 1.0
    low, high = np.where(one, 1.0, low), np.where(one, 1.0, high)
    zero = surv <= 0.0
    low, high = np.where(zero, np.nan, low), np.where(zero, np.nan, high)
    return KaplanMeier(time=uniq, survival=surv, low=low, high=high, at_risk=at_risk, events=d,
                       n=int(t.size), event_count=int(e.sum()), censored_times=np.sort(t[~e]),
                       confidence=confidence, band=band)


def logrank_test(times_a, events_a, times_b, events_b) -> tuple[float, float]:
    """Two-sample log-rank test of equal survival functions.

    Returns:
        (chi2, p): the statistic with one degree of freedom and its p-value
        (``erfc(sqrt(chi2 / 2))``); (0, 1) when there are no events or no variance.
    """
    ta, ea = np.asarray(times_a, np.float64).ravel(), np.asarray(events_a, bool).ravel()
    tb, eb = np.asarray(times_b, np.float64).ravel(), np.asarray(events_b, bool).ravel()
    uniq = np.unique(np.concatenate([ta[ea], tb[eb]]))
    observed = expected = variance = 0.0
    for u in uniq:
        na, nb = np.sum(ta >= u), np.sum(tb >= u)
        da, db = np.sum((ta == u) & ea), np.sum((tb == u) & eb)
        n, dd = na + nb, da + db
        if n == 0:
            continue
        observed += da
        expected += dd * na / n
        if n > 1:
            variance += dd * (na / n) * (nb / n) * (n - dd) / (n - 1)
    if variance <= 0:
        return (0.0, 1.0)
    chi2 = (observed - expected) ** 2 / variance
    return (float(chi2), float(math.erfc(math.sqrt(chi2 / 2.0))))


def pointwise_band(curves, min_count: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Median and quartiles across runs of curves sampled at integer iterations.

    Args:
        curves: Iterable of (iteration (m,), value (m,)) pairs; iterations are integers >= 0 and
            may have gaps (a missing sample is simply absent from that run).
        min_count: Iterations with fewer samples than this are dropped.

    Returns:
        (iteration, median, q25, q75, count), each of shape (k,).
    """
    pairs = [(np.asarray(i, dtype=np.float64).ravel(), np.asarray(v, dtype=np.float64).ravel()) for i, v in curves]
    pairs = [(i[np.isfinite(v) & np.isfinite(i)].astype(np.int64), v[np.isfinite(v) & np.isfinite(i)])
             for i, v in pairs]
    pairs = [(i, v) for i, v in pairs if i.size]
    empty = np.zeros(0)
    if not pairs:
        return empty, empty, empty, empty, empty.astype(np.int64)
    width = int(max(i.max() for i, _ in pairs)) + 1
    table = np.full((len(pairs), width), np.nan)
    for row, (i, v) in enumerate(pairs):
        table[row, i] = v
    count = np.sum(np.isfinite(table), axis=0)
    keep = count >= max(1, int(min_count))
    its = np.flatnonzero(keep)
    if its.size == 0:
        return empty, empty, empty, empty, empty.astype(np.int64)
    q25, med, q75 = np.nanpercentile(table[:, keep], [25.0, 50.0, 75.0], axis=0)
    return its.astype(np.float64), med, q25, q75, count[keep]
