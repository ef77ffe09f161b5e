"""Statistical comparison of Monte Carlo images (as in Mitsuba's own render tests)."""

from __future__ import annotations

import warnings

import numpy as np
from scipy import stats


def sidak_alpha(alpha: float, tests: int) -> float:
    """Per-test significance for a family-wise level ``alpha`` over ``tests`` tests."""
    return 1.0 - (1.0 - alpha) ** (1.0 / max(1, tests))


def mean_test(samples_a: np.ndarray, samples_b: np.ndarray, alpha: float = 0.01, atol: float = 1e-6):
    """Per-pixel test of equal means, Sidak-corrected over all pixels.

    Mitsuba's render tests use a Z-test against a reference of known
    variance. Here both variances are estimated from ``K`` renders each, so
    the statistic is Welch's t (a Z-test whose variance is itself estimated);
    with few renders a plain Z-test would raise false alarms.

    Parameters
    ----------
    samples_a, samples_b : ndarray, shape (K, ...)
        ``K`` independent estimates of each pixel (renders with different seeds).
    alpha : float
        Family-wise false-alarm probability.
    atol : float
        Pixels whose estimates do not vary must agree to this tolerance.

    Returns
    -------
    ok : bool
    p : ndarray
        Two-sided p-value of every pixel (1 where neither mode varies and the means agree).
    threshold : float
        The Sidak-corrected per-pixel significance level.
    """
    a, b = np.asarray(samples_a, float), np.asarray(samples_b, float)
    diff = a.mean(0) - b.mean(0)
    var = a.var(0, ddof=1) / len(a) + b.var(0, ddof=1) / len(b)
    p = np.ones_like(diff)
    noisy = var > atol**2  # float32 round-off is not Monte Carlo variance
    if noisy.any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # near-constant pixels: handled below
            p[noisy] = stats.ttest_ind(a[:, noisy], b[:, noisy], axis=0, equal_var=False).pvalue
    p[~noisy & (np.abs(diff) > atol)] = 0.0
    threshold = sidak_alpha(alpha, diff.size)
    return bool(p.min() >= threshold), p, threshold
