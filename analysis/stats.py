"""Statistics across groups of runs: pure functions over numpy arrays.

Library calls do the statistics (scipy.stats, statsmodels); only what no library offers is written
here: the Vargha-Delaney wrapper, the expected running time (ERT, COCO), the speedup conventions
under censoring, when two groups are paired by seed (:func:`pairing`) and which arm of a
censored pair reached the threshold first (:func:`first_to_threshold`, for the paired sign
test). Every function takes 1-D arrays of per-run values, shape (n_runs,), unless stated.

Conventions for convergence: a run's time is the env step at which it first reached the threshold
(``steps_to_threshold``); a run that never reached it is right-censored at the budget (its
``total_steps``). Censored runs are kept in every estimate, never dropped.
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import asdict, dataclass
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from scipy import stats as st

#: Vargha and Delaney's thresholds on |A12 - 0.5| (0.56, 0.64, 0.71 on A12).
_A12_MAGNITUDES = ((0.21, "large"), (0.14, "medium"), (0.06, "small"))


def _as_1d(values: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float).ravel()
    if arr.size == 0:
        raise ValueError(f"{name} is empty")
    return arr


# --------------------------------------------------------------------------- two-sample comparison
def a12(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> float:
    """Vargha-Delaney A12 = P(X > Y) + 0.5 P(X = Y), from scipy's U statistic for ``x``.

    Args:
        x, y: samples, shapes (n,) and (m,).
    Returns:
        A12 in [0, 1]; 0.5 means no effect, > 0.5 means ``x`` tends to be larger.
    """
    x, y = _as_1d(x, "x"), _as_1d(y, "y")
    return float(st.mannwhitneyu(x, y, alternative="two-sided").statistic / (x.size * y.size))


def a12_magnitude(value: float) -> str:
    """'negligible' | 'small' | 'medium' | 'large', by Vargha and Delaney's thresholds."""
    gap = abs(value - 0.5)
    for bound, label in _A12_MAGNITUDES:
        if gap >= bound - 1e-12:
            return label
    return "negligible"


def mann_whitney(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray
) -> tuple[float, float]:
    """Two-sided Mann-Whitney U test. Returns (U for ``x``, p-value).

    When every value in both samples is the same the test has no information; the p-value is then
    1.0 (scipy would give NaN), so a Holm correction over a family still works.
    """
    x, y = _as_1d(x, "x"), _as_1d(y, "y")
    res = st.mannwhitneyu(x, y, alternative="two-sided")
    p = float(res.pvalue)
    return float(res.statistic), (1.0 if math.isnan(p) else p)


def holm(
    pvalues: Sequence[float] | np.ndarray, *, alpha: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """Holm-Bonferroni over one family. Returns (adjusted p, reject), both shape (k,).

    Calls ``statsmodels.stats.multitest.multipletests(p, method="holm")``: its default method is
    Holm-Sidak, not Holm.
    """
    from statsmodels.stats.multitest import multipletests

    p = np.asarray(pvalues, dtype=float).ravel()
    if p.size == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    reject, adjusted, _, _ = multipletests(p, alpha=alpha, method="holm")
    return np.asarray(adjusted, dtype=float), np.asarray(reject, dtype=bool)


#: Fewest seeds two groups must share, with no other seed in either, for the analysis to pair
#: them by seed on its own (a design that declares its pairing overrides this).
MIN_PAIRS = 5

MANN_WHITNEY, WILCOXON, SIGN, LOGRANK = ("Mann-Whitney U", "Wilcoxon signed-rank",
                                         "paired sign test", "log-rank")


@dataclass(frozen=True)
class Pairing:
    """Whether two groups are compared as pairs matched by seed, and why.

    ``seeds``: the shared seeds the pairs are matched on, sorted (empty when unpaired);
    ``reason``: the words the output shows next to the test (``"paired by seed: 20 shared
    seeds"``).
    """

    paired: bool
    seeds: tuple[int, ...]
    reason: str


def pairing(
    seeds_a: Sequence[int], seeds_b: Sequence[int], *, declared: bool | None = None,
    min_pairs: int = MIN_PAIRS,
) -> Pairing:
    """Decide whether two groups are paired by seed.

    Args:
        seeds_a, seeds_b: the seed of each run (or training) of the two groups, shapes (n_a,),
            (n_b,).
        declared: the design's own word (a stored-config flag): True pairs over the shared
            seeds whatever their number, False never pairs; None detects it from the data:
            both seed sets equal and at least ``min_pairs`` large.
    Returns:
        A :class:`Pairing`. A seed that repeats within a group cannot match one pair, so such
        groups are never paired (the reason says so, also when the design declares pairing).
    """
    a, b = [int(s) for s in seeds_a], [int(s) for s in seeds_b]
    shared = tuple(sorted(set(a) & set(b)))
    if len(set(a)) < len(a) or len(set(b)) < len(b):
        return Pairing(False, (), "unpaired: a seed repeats within a group")
    if declared is False:
        return Pairing(False, (), "unpaired: the design declares the groups independent")
    if declared is True:
        if not shared:
            return Pairing(False, (), "unpaired: declared paired by seed, but no seed is shared")
        left = len(set(a) | set(b)) - len(shared)
        extra = f", {left} unmatched runs left out" if left else ""
        return Pairing(True, shared, f"paired by seed (declared by the design): "
                                     f"{len(shared)} shared seeds{extra}")
    if set(a) != set(b):
        return Pairing(False, (), f"unpaired: the seed sets differ ({len(shared)} shared)")
    if len(shared) < min_pairs:
        return Pairing(False, (), f"unpaired: only {len(shared)} shared seeds (fewer than "
                                  f"{min_pairs})")
    return Pairing(True, shared, f"paired by seed: {len(shared)} shared seeds")


def matched(values: Sequence[float] | np.ndarray, seeds: Sequence[int],
            order: Sequence[int]) -> np.ndarray:
    """``values`` (n,) of runs with ``seeds`` (n,), reordered to the seeds of ``order`` (k,)."""
    at = {int(s): i for i, s in enumerate(seeds)}
    v = np.asarray(values)
    return v[[at[int(s)] for s in order]]


def wilcoxon_signed_rank(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray
) -> tuple[float, float]:
    """Two-sided Wilcoxon signed-rank test over pairs (x[i], y[i]), ``scipy.stats.wilcoxon``
    with its defaults (zero differences dropped, exact p for small samples). Returns (W, p),
    W the smaller of the two rank sums.

    When every difference is zero the test has no information: (0.0, 1.0).
    """
    x, y = _as_1d(x, "x"), _as_1d(y, "y")
    if x.shape != y.shape:
        raise ValueError("paired samples must have the same length")
    if not np.any(x != y):
        return 0.0, 1.0
    res = st.wilcoxon(x, y)
    p = float(res.pvalue)
    return float(res.statistic), (1.0 if math.isnan(p) else p)


def first_to_threshold(
    times_a: Sequence[float] | np.ndarray, reached_a: Sequence[bool] | np.ndarray,
    times_b: Sequence[float] | np.ndarray, reached_b: Sequence[bool] | np.ndarray,
) -> tuple[int, int, int]:
    """Per pair (a[i], b[i]) of censored times, which arm is known to reach the threshold first.

    a is first where it reached at t_a and b had not: b reached later (t_b > t_a) or was
    censored no earlier (t_b >= t_a, still at risk at t_a); likewise b. Every other pair says
    nothing: both censored, both reached at the same step, or one censored before the other's
    time (its own time is unknown). Returns (a first, b first, uninformative).
    """
    ta, tb = _as_1d(times_a, "times_a"), _as_1d(times_b, "times_b")
    ra, rb = np.asarray(reached_a, bool).ravel(), np.asarray(reached_b, bool).ravel()
    if not (ta.shape == tb.shape == ra.shape == rb.shape):
        raise ValueError("paired censored samples must have the same length")
    a_first = ra & ((ta < tb) | (~rb & (ta <= tb)))
    b_first = rb & ((tb < ta) | (~ra & (tb <= ta)))
    n_a, n_b = int(a_first.sum()), int(b_first.sum())
    return n_a, n_b, int(ta.size - n_a - n_b)


def paired_sign_test(
    times_a: Sequence[float] | np.ndarray, reached_a: Sequence[bool] | np.ndarray,
    times_b: Sequence[float] | np.ndarray, reached_b: Sequence[bool] | np.ndarray,
) -> tuple[int, int, float]:
    """Two-sided exact sign test of censored times paired by seed. Returns (a first, b first, p).

    Why this test for times to threshold (runs that never reached it censored at their budget)
    of groups that share seeds: the log-rank test assumes independent groups; stratified by
    seed pair, it reduces to counting, over the pairs, which arm reached the threshold first
    (each informative pair adds +-1/2 with variance 1/4; see :func:`first_to_threshold`), and
    this is its exact form: ``scipy.stats.binomtest(a first, a first + b first, 0.5)``. The
    direction of a pair is known even where one run is censored, so no censored time is
    treated as observed; the price is that magnitudes are ignored (less power than a Wilcoxon
    on exact times). No informative pair: p = 1.0.
    """
    n_a, n_b, _ = first_to_threshold(times_a, reached_a, times_b, reached_b)
    if n_a + n_b == 0:
        return n_a, n_b, 1.0
    return n_a, n_b, float(st.binomtest(n_a, n_a + n_b, 0.5).pvalue)


def compare_pair(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, *,
    seeds_x: Sequence[int] | None = None, seeds_y: Sequence[int] | None = None,
    declared: bool | None = None, reached_x: Sequence[bool] | np.ndarray | None = None,
    reached_y: Sequence[bool] | np.ndarray | None = None,
) -> dict[str, object]:
    """One two-sided comparison of two groups, paired by seed where :func:`pairing` says so.

    Args:
        x, y: per-run values, shapes (n_x,), (n_y,).
        seeds_x, seeds_y: the seed of each value (same shapes); None: unpaired.
        declared: the design's pairing flag (see :func:`pairing`).
        reached_x, reached_y: for censored times (values at the budget where never reached),
            bool of the same shapes: a paired comparison is then :func:`paired_sign_test`
            instead of the Wilcoxon signed-rank test, whose differences would treat censored
            times as observed.
    Returns:
        n_a, n_b, median_a, median_b, test (its name), paired, test_reason, n_pairs, statistic
        (U; W; or the pairs where a came first), U (Mann-Whitney only, else None), p,
        median_diff (median of the paired differences a - b; None unpaired, and for censored
        times, whose differences are not known), a12 and its
        magnitude (over the groups' values, paired or not).
    """
    xa, xb = _as_1d(x, "a"), _as_1d(y, "b")
    pair = (pairing(seeds_x, seeds_y, declared=declared) if seeds_x is not None
            and seeds_y is not None else Pairing(False, (), "unpaired: no seeds"))
    effect = a12(xa, xb)
    row: dict[str, object] = {
        "n_a": int(xa.size), "n_b": int(xb.size),
        "median_a": float(np.median(xa)), "median_b": float(np.median(xb)),
        "paired": pair.paired, "test_reason": pair.reason, "n_pairs": len(pair.seeds),
        "U": None, "median_diff": None, "a12": effect, "magnitude": a12_magnitude(effect),
    }
    if not pair.paired:
        u, p = mann_whitney(xa, xb)
        row.update(test=MANN_WHITNEY, statistic=u, U=u, p=p)
        return row
    order = pair.seeds
    pa, pb = matched(xa, seeds_x, order), matched(xb, seeds_y, order)
    if reached_x is not None and reached_y is not None:
        first_a, _, p = paired_sign_test(pa, matched(reached_x, seeds_x, order),
                                         pb, matched(reached_y, seeds_y, order))
        row.update(test=SIGN, statistic=float(first_a), p=p)
    else:
        w, p = wilcoxon_signed_rank(pa, pb)
        row.update(test=WILCOXON, statistic=w, p=p, median_diff=float(np.median(pa - pb)))
    return row


def holm_by_family(
    pvalues: Sequence[float] | np.ndarray, families: Sequence[object], *, alpha: float = 0.05
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Holm-Bonferroni within each family of a partition of the tests.

    Args:
        pvalues: (k,) raw p-values.
        families: (k,) the family of each test (any hashable); tests with equal families are
            corrected together, each family on its own.
    Returns:
        (adjusted p (k,), reject at ``alpha`` (k,) bool, family size (k,) int).
    """
    p = np.asarray(pvalues, dtype=float).ravel()
    if len(families) != p.size:
        raise ValueError("one family per p-value")
    adjusted, reject = np.zeros(p.size), np.zeros(p.size, dtype=bool)
    sizes = np.zeros(p.size, dtype=int)
    members: dict[object, list[int]] = {}
    for i, f in enumerate(families):
        members.setdefault(f, []).append(i)
    for idx in members.values():
        adj, rej = holm(p[idx], alpha=alpha)
        adjusted[idx], reject[idx], sizes[idx] = adj, rej, len(idx)
    return adjusted, reject, sizes


def compare_all_pairs(
    samples: Mapping[str, Sequence[float] | np.ndarray], *, alpha: float = 0.05,
    seeds: Mapping[str, Sequence[int]] | None = None,
    declared: Callable[[str, str], bool | None] | None = None,
    reached: Mapping[str, Sequence[bool] | np.ndarray] | None = None,
) -> list[dict[str, object]]:
    """All pairwise two-sided tests within one family (:func:`compare_pair`: Mann-Whitney, or
    paired by seed where the groups share their seeds), Holm-corrected together.

    Args:
        samples: group label -> values, shape (n_g,) each; pairs follow the mapping's order.
        seeds: group label -> the seed of each value (same shapes); None: all unpaired.
        declared: (a, b) -> the design's pairing flag for the two groups, None where it says
            nothing.
        reached: group label -> bool (n_g,) where the values are censored times.
    Returns:
        One dict per pair (a, b): :func:`compare_pair`'s keys plus a, b, p_holm and reject (at
        alpha after Holm over the pairs).
    """
    labels = list(samples)
    rows: list[dict[str, object]] = []
    for a, b in itertools.combinations(labels, 2):
        xa, xb = _as_1d(samples[a], a), _as_1d(samples[b], b)
        rows.append({"a": a, "b": b, **compare_pair(
            xa, xb,
            seeds_x=None if seeds is None else seeds[a],
            seeds_y=None if seeds is None else seeds[b],
            declared=None if declared is None else declared(a, b),
            reached_x=None if reached is None else reached[a],
            reached_y=None if reached is None else reached[b])})
    adjusted, reject = holm([r["p"] for r in rows], alpha=alpha)
    for row, p_adj, rej in zip(rows, adjusted, reject, strict=True):
        row["p_holm"] = float(p_adj)
        row["reject"] = bool(rej)
    return rows


# ------------------------------------------------------------------------------ success and KM
def wilson_interval(successes: int, n: int, *, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a success rate (statsmodels ``proportion_confint``)."""
    from statsmodels.stats.proportion import proportion_confint

    if n <= 0:
        raise ValueError("n must be positive")
    lo, hi = proportion_confint(successes, n, alpha=1.0 - confidence, method="wilson")
    return _unit(lo), _unit(hi)


#: Below this distance from 0 or 1 a bound is rounding noise (statsmodels gives 2.776e-17 for
#: the lower bound at 0 successes).
_UNIT_NOISE = 1e-12


def _unit(value: float) -> float:
    """A bound in [0, 1] with numerical noise next to either end removed."""
    v = min(max(float(value), 0.0), 1.0)
    if v < _UNIT_NOISE:
        return 0.0
    if v > 1.0 - _UNIT_NOISE:
        return 1.0
    return v


def censored(
    times: Sequence[float] | np.ndarray, reached: Sequence[bool] | np.ndarray
) -> st.CensoredData:
    """scipy CensoredData: ``times`` (n,) where ``reached`` (n,) bool; the rest right-censored."""
    t = _as_1d(times, "times")
    ok = np.asarray(reached, dtype=bool).ravel()
    if ok.shape != t.shape:
        raise ValueError("times and reached must have the same shape")
    return st.CensoredData(uncensored=t[ok], right=t[~ok])


def km_median(times: Sequence[float] | np.ndarray, reached: Sequence[bool] | np.ndarray) -> float:
    """Kaplan-Meier median time to threshold, from ``scipy.stats.ecdf`` on censored data.

    The median is the smallest time t with S(t) <= 0.5. Returns inf when the survival curve never
    falls to 0.5 (half or more of the runs censored before reaching it): the median is then only
    known to exceed the largest observed time.
    """
    ok = np.asarray(reached, dtype=bool).ravel()
    if not ok.any():
        return math.inf
    sf = st.ecdf(censored(times, ok)).sf
    below = np.nonzero(sf.probabilities <= 0.5 + 1e-12)[0]
    return float(sf.quantiles[below[0]]) if below.size else math.inf


def logrank(
    times_a: Sequence[float] | np.ndarray, reached_a: Sequence[bool] | np.ndarray,
    times_b: Sequence[float] | np.ndarray, reached_b: Sequence[bool] | np.ndarray,
) -> tuple[float, float]:
    """Two-sided log-rank test (``scipy.stats.logrank``). Returns (z, p).

    z > 0: group a reaches the threshold sooner than expected under equal hazards. When neither
    group ever reaches it the test has no information: (0.0, 1.0).
    """
    ra, rb = np.asarray(reached_a, bool).ravel(), np.asarray(reached_b, bool).ravel()
    if not ra.any() and not rb.any():
        return 0.0, 1.0
    res = st.logrank(censored(times_a, ra), censored(times_b, rb))
    return float(res.statistic), float(res.pvalue)


# ------------------------------------------------------------------------------------------ ERT
def ert(times: Sequence[float] | np.ndarray, reached: Sequence[bool] | np.ndarray) -> float:
    """Expected running time (COCO): steps spent by all runs / number of successful runs.

    Failed runs count with the steps they used (their censoring time, the budget).
    inf when no run succeeded.
    """
    t = _as_1d(times, "times")
    ok = np.asarray(reached, dtype=bool).ravel()
    n_ok = int(ok.sum())
    return float(t.sum() / n_ok) if n_ok else math.inf


# -------------------------------------------------------------------------------------- speedup
#: How a CI whose ends were cut back to the largest value the metric can show is marked.
CAPPED_NOTE = "(CI capped at max)"
#: How a speedup's bootstrap resampled the runs (:func:`speedup`, ``Estimate.bootstrap``).
PAIRED_BOOTSTRAP, UNPAIRED_BOOTSTRAP = "paired", "unpaired"


@dataclass(frozen=True)
class Estimate:
    """A point estimate with a bootstrap percentile CI.

    The CI is NaN when an arm has a single run (nothing to resample).
    ``bounded`` is False when censoring leaves the upper end of the CI unbounded (inf); the value
    is then reported only as a lower bound, ``> lower_bound``. ``lower_bound`` is ``ci_low``, or
    where that is inf too (the baseline essentially never reached the threshold), the point
    estimate with every unreached quantity replaced by the smallest value it could have.
    ``ci_capped``: the CI's ends were cut back to the largest value the metric can show
    (:meth:`capped`). ``bootstrap``: ``"paired"`` where the two arms' runs were resampled
    jointly by seed, ``"unpaired"`` where each arm on its own (:func:`speedup`).
    """

    estimate: float
    ci_low: float
    ci_high: float
    bounded: bool
    lower_bound: float
    ci_capped: bool = False
    bootstrap: str = UNPAIRED_BOOTSTRAP

    def as_dict(self) -> dict[str, object]:
        return asdict(self)

    def at_limit(self, limit: float | None) -> bool:
        """Whether the point estimate itself is a speedup (> 1) at ``limit``, the largest value
        the metric can show (see :func:`speedup_limit`): only then is the true speedup
        possibly larger than shown. Never for an unknown (None/inf) limit, never for a
        slowdown, and never because only the CI reaches the limit."""
        if limit is None or not math.isfinite(limit) or not math.isfinite(self.estimate):
            return False
        return self.estimate > 1.0 and self.estimate >= limit * (1.0 - 1e-9)

    def reaches(self, limit: float | None) -> bool:
        """Same as :meth:`at_limit` (before issue 23 it also held where only the top of the CI
        reached the limit)."""
        return self.at_limit(limit)

    def capped(self, limit: float | None) -> Estimate:
        """This estimate with its CI ends (and lower bound) cut back to ``limit``, the largest
        value the metric can show, ``ci_capped`` True where one was; itself for an unknown
        limit or where nothing exceeds it. An upper end that was unbounded (inf) becomes the
        limit, so the estimate is then bounded."""
        if limit is None or not math.isfinite(limit):
            return self
        lim = float(limit)

        def cap(v: float) -> float:
            return lim if not math.isnan(v) and v > lim else v

        low, high, lower = cap(self.ci_low), cap(self.ci_high), cap(self.lower_bound)
        if low == self.ci_low and high == self.ci_high or (
                math.isnan(self.ci_low) and math.isnan(self.ci_high)):
            return self
        bounded = self.bounded or (math.isfinite(self.estimate) and math.isfinite(high))
        return Estimate(estimate=self.estimate, ci_low=low, ci_high=high, bounded=bounded,
                        lower_bound=lower if bounded else self.lower_bound, ci_capped=True,
                        bootstrap=self.bootstrap)

    def text(self, fmt: str = "{:.3g}", *, limit: float | None = None) -> str:
        """'2.1 [1.6, 2.9]', '2.1' without a CI, or '> 1.6' when only a lower bound is known.

        With a ``limit`` (the largest speedup the metric can show): 'at least 2.1' where the
        point estimate itself is a speedup at the limit (the true speedup may be larger; the
        metric's floor hides it; :meth:`at_limit`); otherwise CI ends beyond the limit are
        cut back to it (:meth:`capped`), which the text says: '2.1 [1.6, 2.4] (CI capped at
        max)'. A slowdown never reads 'at least'."""
        est = self.capped(limit)
        if est.at_limit(limit):
            return "at least " + fmt.format(est.estimate)
        if not est.bounded:
            return "> " + fmt.format(est.lower_bound)
        if math.isnan(est.ci_low):
            return fmt.format(est.estimate)
        low, high = fmt.format(est.ci_low), fmt.format(est.ci_high)
        note = f" {CAPPED_NOTE}" if est.ci_capped else ""
        return f"{fmt.format(est.estimate)} [{low}, {high}]{note}"


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    # inf / inf: neither arm reached (its median, or any success) in that resample. It says
    # nothing about which is faster, so it counts as no speedup (1).
    num, den = np.asarray(num, float), np.asarray(den, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = num / den
    return np.where(np.isinf(num) & np.isinf(den), 1.0, out)


def _km_median_rows(t: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """KM median of every row of (B, n) times / reached; inf where undefined: what
    :func:`km_median` gives each row, computed for all rows at once (a bootstrap has
    thousands; scipy's ecdf per row took ~0.4 ms each).

    Per row the runs sorted by time, at equal times reached before censored (a run censored at
    t is still at risk at t), S multiplied by (1 - 1/at-risk) at each reached run: a block of d
    tied events gives (1 - d/r) as Kaplan-Meier's product does, and the first position where
    S <= 0.5 lies in the block of the first time where it does."""
    t = np.asarray(t, dtype=float)
    ok = np.asarray(ok, dtype=bool)
    if t.ndim != 2 or t.shape != ok.shape:
        raise ValueError("times and reached must be (B, n) arrays of one shape")
    if t.shape[1] == 0:
        return np.full(t.shape[0], math.inf)
    order = np.lexsort((~ok, t), axis=-1)
    ts = np.take_along_axis(t, order, axis=-1)
    ev = np.take_along_axis(ok, order, axis=-1)
    at_risk = t.shape[1] - np.arange(t.shape[1], dtype=float)
    surv = np.cumprod(np.where(ev, 1.0 - 1.0 / at_risk, 1.0), axis=-1)
    hit = surv <= 0.5 + 1e-12
    first = np.argmax(hit, axis=-1)
    med = ts[np.arange(t.shape[0]), first]
    return np.where(hit.any(axis=-1), med, math.inf)


def _km_median_floor(t: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Smallest possible KM median per row: an undefined one exceeds the largest time."""
    m = _km_median_rows(t, ok)
    return np.where(np.isinf(m), t.max(axis=-1), m)


def _ert_rows(t: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """ERT of every row of (B, n) times / reached; inf where no run succeeded."""
    n_ok = ok.sum(axis=-1)
    return np.where(n_ok > 0, t.sum(axis=-1) / np.maximum(n_ok, 1), np.inf)


def _ert_floor(t: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Smallest possible ERT per row: with no success yet, at least all steps spent so far."""
    e = _ert_rows(t, ok)
    return np.where(np.isinf(e), t.sum(axis=-1), e)


Summary = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _bootstrap_ratio(
    base: tuple[np.ndarray, np.ndarray],
    new: tuple[np.ndarray, np.ndarray],
    summary: Summary,
    floor: Summary,
    *, n_resamples: int, confidence: float, seed: int, paired: bool = False,
) -> Estimate:
    """Ratio summary(base) / summary(new) with a percentile bootstrap CI.

    Unpaired: scipy.stats.bootstrap resamples run indices independently within each arm
    (paired=False), so a run's (time, reached) pair stays together. Paired (``base`` and
    ``new`` aligned by seed, the same length): one resample of seed indices picks both arms'
    runs of those seeds, so the CI reflects the pairing the paired test uses.
    """
    (tb, ob), (tn, on) = base, new
    if paired and tb.shape != tn.shape:
        raise ValueError("a paired bootstrap needs arms aligned by seed (the same length)")
    kind = PAIRED_BOOTSTRAP if paired else UNPAIRED_BOOTSTRAP
    point = float(_ratio(summary(tb[None], ob[None]), summary(tn[None], on[None]))[0])
    floor_point = float(_ratio(floor(tb[None], ob[None]), summary(tn[None], on[None]))[0])
    if tb.size < 2 or tn.size < 2:  # nothing to resample: no CI
        finite = math.isfinite(point)
        return Estimate(estimate=point, ci_low=math.nan, ci_high=math.nan, bounded=finite,
                        lower_bound=point if finite else floor_point, bootstrap=kind)

    def statistic(ib: np.ndarray, in_: np.ndarray, axis: int = -1) -> np.ndarray:
        # scipy calls this with (n,) index arrays for the point and (batch, n) for resamples
        squeeze = ib.ndim == 1
        ib, in_ = np.atleast_2d(ib).astype(np.int64), np.atleast_2d(in_).astype(np.int64)
        out = _ratio(summary(tb[ib], ob[ib]), summary(tn[in_], on[in_]))
        return out[0] if squeeze else out

    def paired_statistic(i: np.ndarray, axis: int = -1) -> np.ndarray:
        return statistic(i, i, axis)

    data = ((np.arange(tb.size, dtype=float),) if paired else
            (np.arange(tb.size, dtype=float), np.arange(tn.size, dtype=float)))
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        res = st.bootstrap(
            data, paired_statistic if paired else statistic, paired=False, vectorized=True,
            method="percentile", n_resamples=n_resamples, confidence_level=confidence,
            rng=np.random.default_rng(seed),
        )
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    bounded = math.isfinite(hi) and math.isfinite(point)
    lower = lo if math.isfinite(lo) else floor_point
    return Estimate(estimate=point, ci_low=lo, ci_high=hi, bounded=bounded, lower_bound=lower,
                    bootstrap=kind)


def speedup(
    base_times: Sequence[float] | np.ndarray, base_reached: Sequence[bool] | np.ndarray,
    new_times: Sequence[float] | np.ndarray, new_reached: Sequence[bool] | np.ndarray,
    *, n_resamples: int = 2000, confidence: float = 0.95, seed: int = 0,
    base_seeds: Sequence[int] | None = None, new_seeds: Sequence[int] | None = None,
    declared: bool | None = None,
) -> dict[str, Estimate]:
    """How many times faster ``new`` reaches the threshold than ``base``.

    Args:
        base_times, new_times: time per run, shapes (n_base,), (n_new,); censored runs at the
            budget.
        base_reached, new_reached: bool, same shapes; False = right-censored.
        base_seeds, new_seeds: the seed of each run (same shapes); with ``declared`` (the
            design's pairing flag) they decide, as for the tests, whether the arms are paired
            by seed (:func:`pairing`). None: unpaired.
    Returns:
        {"median": KM-median(base) / KM-median(new), "ert": ERT(base) / ERT(new)}, each with a
        percentile bootstrap CI (seeded). Paired arms: the estimate is over the shared seeds'
        runs (those the paired test uses; the same runs as the groups' own unless a declared
        pairing leaves unmatched runs out) and each resample draws seeds, taking both arms'
        runs of each drawn seed (``bootstrap="paired"``); unpaired: runs resampled
        independently within each arm (``bootstrap="unpaired"``). An estimate whose CI is
        unbounded above (e.g. the baseline's median never reached) has ``bounded=False`` and
        is reported as the lower bound ``> lower_bound``.
    """
    base = (_as_1d(base_times, "base_times"), np.asarray(base_reached, bool).ravel())
    new = (_as_1d(new_times, "new_times"), np.asarray(new_reached, bool).ravel())
    pair = (pairing(base_seeds, new_seeds, declared=declared)
            if base_seeds is not None and new_seeds is not None else None)
    paired = pair is not None and pair.paired
    if paired:
        base = tuple(matched(v, base_seeds, pair.seeds) for v in base)
        new = tuple(matched(v, new_seeds, pair.seeds) for v in new)
    opts = dict(n_resamples=n_resamples, confidence=confidence, seed=seed, paired=paired)
    return {
        "median": _bootstrap_ratio(base, new, _km_median_rows, _km_median_floor, **opts),
        "ert": _bootstrap_ratio(base, new, _ert_rows, _ert_floor, **opts),
    }


def speedup_limit(base_time: float, floor: float | None) -> float | None:
    """The largest speedup over a baseline that a metric can show: ``base_time / floor``.

    A metric cannot fire before its floor (:mod:`symreward.convergence`), so a group's time is
    at least the floor and its speedup over a baseline summarised by ``base_time`` (KM median or
    ERT) at most this. None when unknown: no floor, or a baseline that never got there (inf).
    """
    if floor is None or not floor > 0 or not math.isfinite(base_time):
        return None
    return float(base_time) / float(floor)


# ----------------------------------------------------------------------- equivalence and power
#: Default equivalence margin of :func:`tost_ratio`: +-10% in steps to threshold, taken
#: symmetric on the log scale: the speedup (base time / new time) within [1/1.1, 1.1].
TOST_MARGIN = 0.10
#: The verdicts of :func:`equivalence_verdict` (the equivalent one names its margin).
FASTER, SLOWER, INCONCLUSIVE = "faster", "slower", "inconclusive"
PAIRED_TOST, WELCH_TOST = "TOST, paired t on log steps", "TOST, Welch t on log steps"


def equivalent_text(margin: float = TOST_MARGIN) -> str:
    """'equivalent within 10%': the verdict of a TOST with ``margin``."""
    return f"equivalent within {100 * margin:g}%"


def tost_bounds(margin: float = TOST_MARGIN) -> tuple[float, float]:
    """The speedup ratios (base / new steps) that a TOST with ``margin`` calls equivalent:
    ``(1 / (1 + margin), 1 + margin)``, symmetric on the log scale (+-log 1.1 for 10%)."""
    if not margin > 0:
        raise ValueError("the equivalence margin must be positive")
    return 1.0 / (1.0 + margin), 1.0 + margin


def tost_ratio(
    base_times: Sequence[float] | np.ndarray, base_reached: Sequence[bool] | np.ndarray,
    new_times: Sequence[float] | np.ndarray, new_reached: Sequence[bool] | np.ndarray, *,
    paired: bool, margin: float = TOST_MARGIN,
) -> dict[str, object]:
    """Two one-sided tests (TOST) that new and base reach the threshold equally fast, within
    ``margin`` (:func:`tost_bounds`), on log steps to threshold.

    Paired (the arms aligned by seed, shapes (n,)): ``statsmodels.stats.weightstats.
    ttost_paired`` on the per-seed log speedups log(base) - log(new); unpaired: ``ttost_ind``
    (Welch, ``usevar="unequal"``) on the two arms' log times. Censored runs (never reached;
    their time is the budget): a pair where both never reached says nothing and is left out,
    as in :func:`paired_sign_test`. Any other censored run's time is only known to exceed its
    budget, so its difference from its partner is larger than the budget shows, by an unknown
    amount, and no finite value is conservative for an equivalence claim: equivalence is then
    withheld (p = 1.0, ``note`` says why). p = 1.0 too with fewer than 2 usable pairs (runs
    per arm).

    Returns:
        test, p (the larger one-sided p), p_lower / p_upper (the one-sided p's), ratio (the
        geometric-mean speedup, exp of the mean log difference), ratio_low / ratio_high (the
        equivalence bounds on it), margin, n (usable pairs; unpaired: the smaller arm), note
        (None, or why p is 1.0 without a test).
    """
    from statsmodels.stats.weightstats import ttost_ind, ttost_paired

    tb, tn = _as_1d(base_times, "base_times"), _as_1d(new_times, "new_times")
    rb, rn = np.asarray(base_reached, bool).ravel(), np.asarray(new_reached, bool).ravel()
    low_ratio, high_ratio = tost_bounds(margin)
    low, upp = math.log(low_ratio), math.log(high_ratio)
    out: dict[str, object] = {"test": PAIRED_TOST if paired else WELCH_TOST, "p": 1.0,
                              "p_lower": 1.0, "p_upper": 1.0, "ratio": math.nan,
                              "ratio_low": low_ratio, "ratio_high": high_ratio,
                              "margin": float(margin), "n": 0, "note": None}
    if paired:
        if not (tb.shape == tn.shape == rb.shape == rn.shape):
            raise ValueError("paired censored samples must have the same length")
        keep = rb | rn
        tb, tn, rb, rn = tb[keep], tn[keep], rb[keep], rn[keep]
        n = int(tb.size)
        one_censored = int((rb != rn).sum())
    else:
        n = int(min(tb.size, tn.size))
        one_censored = int((~rb).sum() + (~rn).sum())
    out["n"] = n
    if one_censored:
        what = "pairs with one run" if paired else "runs"
        out["note"] = (f"equivalence withheld: {one_censored} {what} never reached the "
                       f"threshold (their times exceed the budget by an unknown amount)")
        return out
    if n < 2:
        out["note"] = "equivalence withheld: fewer than 2 " + ("pairs" if paired else
                                                                "runs in an arm")
        return out
    lb, ln = np.log(tb), np.log(tn)
    mean = float(np.mean(lb - ln)) if paired else float(np.mean(lb) - np.mean(ln))
    out["ratio"] = math.exp(mean)
    spread = np.std(lb - ln) if paired else max(np.std(lb), np.std(ln))
    if spread == 0:  # no spread: the difference is known exactly
        inside = low < mean < upp
        out.update(p=0.0 if inside else 1.0, p_lower=0.0 if mean > low else 1.0,
                   p_upper=0.0 if mean < upp else 1.0)
        return out
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        p, (_, p_lower, _), (_, p_upper, _) = (
            ttost_paired(lb, ln, low, upp) if paired else
            ttost_ind(lb, ln, low, upp, usevar="unequal"))
    out.update(p=float(p), p_lower=float(p_lower), p_upper=float(p_upper))
    return out


def equivalence_verdict(*, different: bool, faster: bool, equivalence_p: float | None,
                        alpha: float = 0.05, margin: float = TOST_MARGIN) -> str:
    """'faster' / 'slower' where the difference test rejects (``different``, after its
    correction; ``faster``: new reached the threshold sooner), else 'equivalent within 10%'
    where the TOST p (after its correction) is below ``alpha``, else 'inconclusive'."""
    if different:
        return FASTER if faster else SLOWER
    if equivalence_p is not None and equivalence_p < alpha:
        return equivalent_text(margin)
    return INCONCLUSIVE


def min_detectable_speedup_normal(
    sd_log: float, n: int, family_size: int = 1, *, n_other: int | None = None,
    alpha: float = 0.05, power: float = 0.8,
) -> float:
    """The smallest speedup a two-sided test of mean log steps detects with ``power`` at
    ``alpha / family_size``, by the normal approximation.

    Holm's first (smallest-p) step tests at alpha / m, so this Bonferroni level is
    conservative for the family's later steps. ``sd_log``: the SD of one arm's log steps to
    threshold (the baseline's own spread, assumed the same in the other arm); the arms are
    taken as independent (a paired design whose seeds correlate the arms detects less), so
    the difference of means has SE ``sd_log * sqrt(1/n + 1/n_other)`` (``n_other`` = n:
    ``sd_log * sqrt(2/n)``) and the speedup is ``exp((z_{1-a/2} + z_power) * SE)``.
    """
    if n < 1 or family_size < 1:
        raise ValueError("n and family_size must be at least 1")
    level = alpha / family_size
    z = float(st.norm.ppf(1.0 - level / 2.0) + st.norm.ppf(power))
    other = n if n_other is None else n_other
    return math.exp(z * float(sd_log) * math.sqrt(1.0 / n + 1.0 / other))


def _sign_rejects(n: int, level: float) -> np.ndarray:
    """(n + 1, n + 1) bool: whether the two-sided exact sign test rejects at ``level`` (p <=
    level, as Holm's correction decides) with k of N informative pairs for the new arm,
    indexed [N, k], counting only k > N - k (a detected speedup, not a slowdown)."""
    table = np.zeros((n + 1, n + 1), dtype=bool)
    for big_n in range(1, n + 1):
        k = np.arange(big_n + 1)
        p = np.minimum(1.0, 2.0 * st.binom.sf(k - 1, big_n, 0.5))
        table[big_n, : big_n + 1] = (k > big_n - k) & (p <= level * (1.0 + 1e-12))
    return table


def min_detectable_speedup_sign(
    base_times: Sequence[float] | np.ndarray, base_reached: Sequence[bool] | np.ndarray,
    n_pairs: int, family_size: int = 1, *, alpha: float = 0.05, power: float = 0.8,
    n_sim: int = 2000, seed: int = 0, max_speedup: float = 1000.0, tol: float = 1e-3,
) -> float | None:
    """The smallest speedup the paired sign test (:func:`paired_sign_test`) detects with
    ``power`` at ``alpha / family_size`` over ``n_pairs`` seeds, by simulation from the
    baseline's own runs.

    Holm's first step tests at alpha / m: this Bonferroni level is conservative for the later
    steps. Each of ``n_sim`` simulated experiments (fixed RNG ``seed``; the same draws for
    every speedup) draws n_pairs baseline runs and, independently, n_pairs more whose times
    are divided by the speedup s (the new arm; independent draws: a design whose seeds
    correlate the arms detects less); a drawn run that never reached the threshold stays
    censored at its budget in the new arm too (a conservative choice: its true time is
    unknown). Power is the share of experiments whose sign test rejects in favour of the new
    arm; the smallest s with power >= ``power`` is found by bisection on log s to ``tol``.

    Args:
        base_times: (n_base,) the baseline's steps to threshold (the budget where never
            reached); base_reached: (n_base,) bool.
    Returns:
        The speedup, or None where none up to ``max_speedup`` is detected (too few pairs:
        the smallest p of n pairs, 2^(1-n), is above alpha / m; or too many censored runs).
    """
    t = _as_1d(base_times, "base_times")
    ok = np.asarray(base_reached, bool).ravel()
    if ok.shape != t.shape:
        raise ValueError("times and reached must have the same shape")
    level = alpha / family_size
    if n_pairs < 1 or 2.0 ** (1 - n_pairs) > level * (1.0 + 1e-12):
        return None
    rejects = _sign_rejects(n_pairs, level)
    rng = np.random.default_rng(seed)
    ib = rng.integers(0, t.size, size=(n_sim, n_pairs))
    in_ = rng.integers(0, t.size, size=(n_sim, n_pairs))
    tb, rb, tn0, rn = t[ib], ok[ib], t[in_], ok[in_]

    def power_at(log_s: float) -> float:
        tn = np.where(rn, tn0 / math.exp(log_s), tn0)
        new_first = rn & ((tn < tb) | (~rb & (tn <= tb)))
        base_first = rb & ((tb < tn) | (~rn & (tb <= tn)))
        k = new_first.sum(axis=1)
        return float(rejects[k + base_first.sum(axis=1), k].mean())

    low, high = 0.0, math.log(max_speedup)
    if power_at(high) < power:
        return None
    if power_at(low) >= power:
        return 1.0
    while high - low > tol:
        mid = 0.5 * (low + high)
        if power_at(mid) >= power:
            high = mid
        else:
            low = mid
    return math.exp(high)


# ----------------------------------------------------------------------------------------- IQM
def iqm(values: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean: ``scipy.stats.trim_mean(values, 0.25)`` (rliable's aggregate_iqm)."""
    return float(st.trim_mean(_as_1d(values, "values"), 0.25))


def iqm_ci(
    values: Sequence[float] | np.ndarray, *, n_resamples: int = 2000, confidence: float = 0.95,
    seed: int = 0,
) -> Estimate:
    """IQM of per-run values, shape (n_runs,), with a seeded percentile bootstrap CI.

    With one run, or all values equal, the CI collapses to the point.
    """
    x = _as_1d(values, "values")
    point = iqm(x)
    if x.size < 2 or np.all(x == x[0]):
        return Estimate(estimate=point, ci_low=point, ci_high=point, bounded=True,
                        lower_bound=point)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = st.bootstrap(
            (x,), lambda s, axis=-1: st.trim_mean(s, 0.25, axis=axis), vectorized=True,
            method="percentile", n_resamples=n_resamples, confidence_level=confidence,
            rng=np.random.default_rng(seed),
        )
    return Estimate(
        estimate=point, ci_low=float(res.confidence_interval.low),
        ci_high=float(res.confidence_interval.high), bounded=True,
        lower_bound=float(res.confidence_interval.low),
    )


# ------------------------------------------------------------------------------- convergence
def convergence_summary(
    times: Sequence[float] | np.ndarray, reached: Sequence[bool] | np.ndarray, *,
    confidence: float = 0.95,
) -> dict[str, object]:
    """Per-group convergence: n, successes, success rate + Wilson CI, KM median, ERT.

    ``km_median`` and ``ert`` are inf where undefined (the median: half or more of the runs
    never reached the threshold; ERT: none did); ``km_median_censored`` / ``ert_censored`` say
    so, for JSON, where inf is written as null.

    Args:
        times: (n_runs,) steps to threshold, or the budget for runs that never reached it.
        reached: (n_runs,) bool.
    """
    t = _as_1d(times, "times")
    ok = np.asarray(reached, dtype=bool).ravel()
    lo, hi = wilson_interval(int(ok.sum()), int(t.size), confidence=confidence)
    median, expected = km_median(t, ok), ert(t, ok)
    return {
        "n": int(t.size), "successes": int(ok.sum()), "success_rate": float(ok.mean()),
        "success_ci_low": lo, "success_ci_high": hi,
        "km_median": median, "km_median_censored": math.isinf(median),
        "ert": expected, "ert_censored": math.isinf(expected),
    }
