"""The paired tests of a comparison: Wilcoxon signed-rank on log ratios, a bootstrap
interval on the median ratio, a sign test on new failures against fixed ones, Holm's
correction over a family of tests."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RatioTest:
    """Paired log ratios ln(new / base) of an error metric.

    Attributes:
        n: pairs with a value on both sides.
        median_ratio: exp(median of the log ratios) (1: no change; > 1: NEW's error larger).
        ci: the bootstrap percentile interval of the median ratio at ``1 - alpha``
            (None with fewer than 3 pairs).
        p: two-sided Wilcoxon signed-rank p-value of the log ratios (1 when every pair is
            equal; zero differences are dropped, as Wilcoxon's own convention).
        min_p: the smallest p-value the test can reach with these pairs (two-sided exact:
            2 / 2^n), so a reader sees when too few pairs can never be significant.
        test: which test gave ``p`` (``Wilcoxon signed-rank``, ``Mann-Whitney U``).
    """

    n: int
    median_ratio: float
    ci: tuple[float, float] | None
    p: float
    min_p: float
    test: str = "Wilcoxon signed-rank"


def ratio_test(base: Sequence[float], new: Sequence[float], *, floor: float, alpha: float,
               seed: int = 0) -> RatioTest:
    """The :class:`RatioTest` of paired values (m); values below ``floor`` count as
    ``floor`` (two runs both under 1 mm are equally good). The bootstrap is seeded:
    the same inputs give the same interval."""
    from scipy import stats

    b = np.maximum(np.asarray(base, dtype=float), floor)
    n_ = np.maximum(np.asarray(new, dtype=float), floor)
    ok = np.isfinite(b) & np.isfinite(n_)
    r = np.log(n_[ok] / b[ok])
    if r.size == 0:
        return RatioTest(0, math.nan, None, 1.0, 1.0)
    median = float(math.exp(np.median(r)))
    nonzero = r[np.abs(r) > 1e-12]
    if nonzero.size == 0:
        p = 1.0
    else:
        p = float(stats.wilcoxon(nonzero, alternative="two-sided").pvalue)
    min_p = min(1.0, 2.0 / 2.0 ** r.size)
    ci = None
    if r.size >= 3 and np.ptp(r) > 0:
        res = stats.bootstrap((r,), np.median, confidence_level=1.0 - alpha, n_resamples=1999,
                              method="percentile", rng=np.random.default_rng(seed))
        ci = (float(math.exp(res.confidence_interval.low)), float(math.exp(res.confidence_interval.high)))
    elif r.size >= 3:
        ci = (median, median)
    return RatioTest(int(r.size), median, ci, p, min_p)


def seed_test(base: Sequence[float], new: Sequence[float], *, alpha: float, seed: int = 0) -> RatioTest:
    """Unpaired comparison of per-seed summaries (each the median log error of a seed's
    runs): Mann-Whitney U, two-sided and exact for small samples. The ratio is
    exp(median NEW - median BASE); its interval a bootstrap of that difference. Used
    when the two folders ran other seeds: the seed, not the point, is then the unit
    (every point of one seed shares that seed's noise)."""
    from scipy import stats

    a = np.asarray([x for x in base if math.isfinite(x)], dtype=float)
    b = np.asarray([x for x in new if math.isfinite(x)], dtype=float)
    if a.size == 0 or b.size == 0:
        return RatioTest(0, math.nan, None, 1.0, 1.0, "Mann-Whitney U")
    ratio = float(math.exp(np.median(b) - np.median(a)))
    same = np.ptp(np.concatenate([a, b])) == 0
    p = 1.0 if same else float(stats.mannwhitneyu(b, a, alternative="two-sided", method="auto").pvalue)
    min_p = min(1.0, 2.0 / math.comb(a.size + b.size, a.size))
    ci = None
    if a.size >= 2 and b.size >= 2 and not same:
        res = stats.bootstrap((a, b), lambda x, y, axis=-1: np.median(y, axis=axis) - np.median(x, axis=axis),
                              confidence_level=1.0 - alpha, n_resamples=1999, method="percentile",
                              rng=np.random.default_rng(seed))
        ci = (float(math.exp(res.confidence_interval.low)), float(math.exp(res.confidence_interval.high)))
    return RatioTest(int(a.size + b.size), ratio, ci, p, min_p, "Mann-Whitney U")


def rank_test_one_sided(base: Sequence[float], new: Sequence[float]) -> tuple[float, float]:
    """One-sided Mann-Whitney p-values (NEW larger, NEW smaller) of per-seed failure
    fractions; 1 when nothing differs."""
    from scipy import stats

    a, b = np.asarray(base, dtype=float), np.asarray(new, dtype=float)
    if a.size == 0 or b.size == 0 or np.ptp(np.concatenate([a, b])) == 0:
        return 1.0, 1.0
    return (float(stats.mannwhitneyu(b, a, alternative="greater").pvalue),
            float(stats.mannwhitneyu(b, a, alternative="less").pvalue))


def sign_test(worse: int, better: int) -> tuple[float, float]:
    """One-sided exact sign-test p-values (worse, better) of ``worse`` pairs that fail
    only in NEW against ``better`` pairs that fail only in BASE (ties left out)."""
    from scipy import stats

    n = worse + better
    if n == 0:
        return 1.0, 1.0
    return (float(stats.binomtest(worse, n, 0.5, alternative="greater").pvalue),
            float(stats.binomtest(better, n, 0.5, alternative="greater").pvalue))


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error at the same alpha)."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    out = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(pvalues[i])))
        out[i] = running
    return out


def _wilcoxon_one_sided(x: np.ndarray, alternative: str) -> float:
    """One-sided Wilcoxon signed-rank p of ``x`` (exact zeros dropped; 1 when none is left)."""
    from scipy import stats

    x = x[np.abs(x) > 1e-12]
    if x.size == 0:
        return 1.0
    return float(stats.wilcoxon(x, alternative=alternative).pvalue)


def equivalence_test(base: Sequence[float], new: Sequence[float], *, floor: float, tolerance: float) -> float:
    """Two one-sided tests (TOST) that the paired log ratios ln(new / base) lie within
    ±ln(1 + ``tolerance``): Wilcoxon signed-rank of the ratios shifted by the margin, one
    test per side; the p-value is the larger of the two (small: the change is *shown*
    to be within the tolerance). ``n`` identical pairs give 2^-n: too few pairs can never
    show equivalence, however alike."""
    if tolerance <= 0.0:
        return 1.0
    b = np.maximum(np.asarray(base, dtype=float), floor)
    n_ = np.maximum(np.asarray(new, dtype=float), floor)
    ok = np.isfinite(b) & np.isfinite(n_)
    r = np.log(n_[ok] / b[ok])
    if r.size == 0:
        return 1.0
    d = math.log1p(tolerance)
    return max(_wilcoxon_one_sided(r - d, "less"), _wilcoxon_one_sided(r + d, "greater"))


def seed_equivalence_test(base: Sequence[float], new: Sequence[float], *, margin: float) -> float:
    """TOST on per-seed summaries (unpaired): Mann-Whitney U that NEW's values shifted by
    ``-margin`` lie below BASE's and shifted by ``+margin`` above them; the larger p."""
    from scipy import stats

    a = np.asarray([x for x in base if math.isfinite(x)], dtype=float)
    b = np.asarray([x for x in new if math.isfinite(x)], dtype=float)
    if a.size == 0 or b.size == 0 or margin <= 0.0:
        return 1.0
    return max(float(stats.mannwhitneyu(b - margin, a, alternative="less").pvalue),
               float(stats.mannwhitneyu(b + margin, a, alternative="greater").pvalue))


def failure_equivalence_test(new_failures: int, pairs: int, margin: float) -> float:
    """Exact one-sided binomial p that the rate of pairs failing only in NEW is below
    ``margin`` (small: at most that fraction of new failures is *shown*); ``n`` pairs
    without a new failure give (1 - margin)^n."""
    from scipy import stats

    if pairs <= 0 or margin <= 0.0:
        return 1.0
    if margin >= 1.0:
        return 0.0
    return float(stats.binomtest(int(new_failures), int(pairs), margin, alternative="less").pvalue)


def seed_failure_equivalence_test(base: Sequence[float], new: Sequence[float], margin: float) -> float:
    """Per-seed failure fractions (unpaired): Mann-Whitney U that NEW's fractions minus
    ``margin`` lie below BASE's (small: NEW fails at most ``margin`` more often)."""
    from scipy import stats

    a, b = np.asarray(base, dtype=float), np.asarray(new, dtype=float)
    if a.size == 0 or b.size == 0 or margin <= 0.0:
        return 1.0
    return float(stats.mannwhitneyu(b - margin, a, alternative="less").pvalue)
