"""The population's statistics: quantiles, P(unstable) with its interval, and robust.h5's datasets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the quantile levels of /robust/summary (the 90 % band and the quartiles around the median)
LEVELS = (0.05, 0.25, 0.5, 0.75, 0.95)
CONFIDENCE = 0.95


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact (Clopper–Pearson) interval of a binomial proportion k/n at ``confidence``.

    lower = B⁻¹(α/2; k, n − k + 1) (0 when k = 0), upper = B⁻¹(1 − α/2; k + 1, n − k) (1 when
    k = n), with B⁻¹ the beta quantile and α = 1 − confidence. It covers the proportion with
    at least the stated probability for every true value (conservative).
    """
    from scipy.stats import beta

    if n <= 0:
        return float("nan"), float("nan")
    alpha = 1.0 - confidence
    low = 0.0 if k == 0 else float(beta.ppf(alpha / 2, k, n - k + 1))
    high = 1.0 if k == n else float(beta.ppf(1 - alpha / 2, k + 1, n - k))
    return low, high


def quantiles(values, ok) -> np.ndarray:
    """(Q, ...) quantiles at :data:`LEVELS` over the valid samples (axis 0), NaN-aware."""
    values = np.asarray(values)[np.asarray(ok, bool)]
    shape = (len(LEVELS),) + values.shape[1:]
    if values.shape[0] == 0:
        return np.full(shape, np.nan)
    with np.errstate(invalid="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)   # an all-NaN column stays NaN
            return np.nanquantile(values.astype(float), LEVELS, axis=0).reshape(shape)


@dataclass
class Probability:
    """P(event) estimated from k of n samples, with its Clopper–Pearson interval."""

    k: int
    n: int
    low: float
    high: float

    @property
    def value(self) -> float:
        return self.k / self.n if self.n else float("nan")

    @classmethod
    def of(cls, events, ok) -> "Probability":
        ok = np.asarray(ok, bool)
        k, n = int(np.count_nonzero(np.asarray(events, bool) & ok)), int(np.count_nonzero(ok))
        low, high = clopper_pearson(k, n)
        return cls(k, n, low, high)

    def text(self) -> str:
        return (f"{self.value:.3g} ({self.k} of {self.n}; {100 * CONFIDENCE:.0f} % interval "
                f"{self.low:.3g}–{self.high:.3g})")
