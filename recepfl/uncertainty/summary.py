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


#: level of the confidence intervals of f_n and ζ (/robust/summary/{fn,zeta}_interval)
INTERVAL_LEVEL = 0.9
INTERVAL_METHOD = ("basic bootstrap: (2 θ̂ − q(1 − α/2), 2 θ̂ − q(α/2)), θ̂ the nominal value, q the sample "
                   "quantiles at positions p (S + 1) (Weibull)")


def interval(values, ok, nominal, level: float = INTERVAL_LEVEL) -> np.ndarray:
    """Confidence interval (2, ...) of the true value behind ``nominal`` from its samples (axis 0).

    The basic (reverse-percentile) bootstrap interval (Davison & Hinkley, *Bootstrap Methods
    and their Application*, eq. 5.6): with θ̂ the nominal estimate (the measured FRF's fit) and
    q(p) the p-quantile of the sample estimates θ̂*,

        [2 θ̂ − q(1 − α/2),  2 θ̂ − q(α/2)],   α = 1 − level.

    It rests on θ̂* − θ̂ being distributed as θ̂ − θ (the samples perturb the measurement as the
    measurement perturbed the truth), so a bias of the refit (θ̂* − θ̂ off-centre) is taken out
    instead of being doubled, as the percentile interval [q(α/2), q(1 − α/2)] does (its centre
    is θ + 2 bias). The quantiles sit at the positions p (S + 1) of the S sorted values (the
    Weibull plotting position, interpolated): when θ̂ − θ and the S values θ̂* − θ̂ are
    exchangeable, the rank of θ̂ − θ among them is uniform on S + 1 places, so the interval
    covers θ with probability exactly ``level`` when α/2 · (S + 1) is a whole number (e.g.
    S = 19, 39, 199) and within 1/(S + 1) otherwise. The usual linear positions p (S − 1) + 1
    put the ends inside the sample's range and cover less: about 0.87 instead of 0.90 for
    S = 60.

    Parameters
    ----------
    values : (S, ...) sample estimates; ok : (S,) bool, the valid samples
    nominal : (...) the estimate from the measured data, θ̂
    level : coverage, in (0, 1)

    Returns
    -------
    (2, ...) lower and upper ends (NaN where no valid sample)
    """
    values = np.asarray(values, float)[np.asarray(ok, bool)]
    nominal = np.asarray(nominal, float)
    alpha = 1.0 - float(level)
    if values.shape[0] == 0:
        return np.full((2,) + nominal.shape, np.nan)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # an all-NaN column stays NaN
        q = np.nanquantile(values, [1 - alpha / 2, alpha / 2], axis=0, method="weibull")
    return 2.0 * nominal[None] - q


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
