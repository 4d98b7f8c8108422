"""Means of correlated series with honest error bars.

Two estimators of the error of the mean of a stationary, correlated series
x_1..x_n, both returning sigma_mean^2 = s^2 g / n, with s^2 the sample
variance and g the statistical inefficiency (the number of samples per
effectively independent one; g = 2 tau_int with tau_int the integrated
autocorrelation time in samples):

- ``integrated_autocorrelation_time``: tau_int = 1/2 + sum_{t>=1} rho(t), summed
  up to the automatic window of Sokal (Sokal, "Monte Carlo methods in
  statistical mechanics", 1997 lecture notes, sec. 3): the smallest M with
  M >= c tau_int(M), c = 5.  This is the estimator used for saturated fluxes
  (analysis.saturation), because it also gives the correlation time needed to
  say how much longer a run must go.
- ``blocking_error``: the blocking transformation (Flyvbjerg & Petersen,
  J. Chem. Phys. 91, 461, 1989) with the optimal-level rule of Lee, Needs &
  Drummond (Phys. Rev. B 84, 245117, 2011; as in the ``pyblock`` package):
  the first level whose block size B = 2^k satisfies B^3 > 2 n (e_k/e_0)^4.
  Used for the runner's quick second-half means and as a cross-check.

For an AR(1) series x_t = phi x_{t-1} + noise of variance sigma^2 (of x), both
tend to sigma^2/n (1 + phi)/(1 - phi), i.e. g = (1 + phi)/(1 - phi).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SOKAL_WINDOW_FACTOR = 5.0


def autocorrelation(x: np.ndarray) -> np.ndarray:
    """Normalised autocorrelation rho(t), t = 0..n-1, of x about its sample mean.

    Uses the biased (1/n) estimator of the autocovariance, by FFT with zero
    padding; rho(0) = 1.  A constant series has rho = [1, 0, 0, ...].
    """
    x = np.asarray(x, float)
    n = len(x)
    if n == 0:
        return np.zeros(0)
    y = x - x.mean()
    size = 1 << int(math.ceil(math.log2(max(2 * n, 2))))
    f = np.fft.rfft(y, size)
    acov = np.fft.irfft(f * np.conjugate(f), size)[:n]
    if acov[0] <= 0.0:
        rho = np.zeros(n)
        rho[0] = 1.0
        return rho
    return acov / acov[0]


def integrated_autocorrelation_time(x: np.ndarray, c: float = SOKAL_WINDOW_FACTOR) -> float:
    """tau_int in samples, by Sokal's automatic window (see the module notes).

    tau_int = 1/2 + sum_{t=1}^{M} rho(t), M the smallest lag with M >= c tau_int(M).
    Never less than 1/2 (negative correlation sums are clipped: g >= 1 errs on
    the safe side).  When no window satisfies the condition (a series shorter
    than about c tau_int), the value at the longest lag is returned, which
    underestimates a long correlation time: such a series is too short anyway,
    and analysis.saturation flags it by its effective sample count.
    """
    rho = autocorrelation(x)
    n = len(rho)
    if n < 2:
        return 0.5
    taus = 0.5 + np.cumsum(rho[1:])  # taus[M - 1] = tau_int(M)
    lags = np.arange(1, n)
    ok = lags >= c * taus
    m = int(np.argmax(ok)) if ok.any() else n - 2
    return max(0.5, float(taus[m]))


def statistical_inefficiency(x: np.ndarray) -> float:
    """g = 2 tau_int (samples per independent sample), at least 1."""
    return max(1.0, 2.0 * integrated_autocorrelation_time(x))


@dataclass(frozen=True)
class MeanEstimate:
    """A mean with its error; g the statistical inefficiency in samples and
    n_eff = n / g the number of effectively independent samples."""
    mean: float
    error: float
    g: float
    n: int

    @property
    def n_eff(self) -> float:
        return self.n / self.g


def correlated_mean(x: np.ndarray) -> MeanEstimate:
    """Mean of x and its error sqrt(s^2 g / n), g from Sokal's window."""
    x = np.asarray(x, float)
    n = len(x)
    if n == 0:
        return MeanEstimate(math.nan, math.inf, 1.0, 0)
    if n == 1:
        return MeanEstimate(float(x[0]), math.inf, 1.0, 1)
    g = statistical_inefficiency(x)
    var = float(x.var(ddof=1))
    return MeanEstimate(float(x.mean()), math.sqrt(var * g / n), g, n)


def blocking_levels(x: np.ndarray, min_blocks: int = 4) -> list[tuple[int, float, float]]:
    """(block size, error of the mean, its uncertainty) per blocking level.

    Level k averages 2^k consecutive samples; its naive error is
    sqrt(var_k / m_k), uncertain by the fraction 1/sqrt(2 (m_k - 1)).
    """
    y = np.asarray(x, float)
    levels = []
    size = 1
    while len(y) >= min_blocks:
        m = len(y)
        err = math.sqrt(float(y.var(ddof=1)) / m)
        levels.append((size, err, err / math.sqrt(2.0 * (m - 1))))
        y = 0.5 * (y[: m // 2 * 2: 2] + y[1: m // 2 * 2: 2])
        size *= 2
    return levels


def blocking_error(x: np.ndarray) -> tuple[float, float, int]:
    """(mean, error of the mean, number of blocks at the chosen level).

    The level is the first with B^3 > 2 n (e_k / e_0)^4 (Lee, Needs & Drummond
    2011).  When no level qualifies the series is too short for its
    correlation time; the largest error over all levels is then returned,
    which errs on the side of too large an error bar.
    """
    x = np.asarray(x, float)
    n = len(x)
    if n < 2:
        return (float(x[0]) if n else math.nan), math.inf, n
    mean = float(x.mean())
    levels = blocking_levels(x)
    if not levels:
        return mean, float(x.std(ddof=1) / math.sqrt(n)), n
    e0 = levels[0][1]
    if e0 == 0.0:
        return mean, 0.0, n
    for size, err, _ in levels:
        if size ** 3 > 2.0 * n * (err / e0) ** 4:
            return mean, err, n // size
    size, err, _ = max(levels, key=lambda level: level[1])
    return mean, err, n // size


def ar1_mean_variance(sigma2: float, phi: float, n: int) -> float:
    """Exact variance of the mean of n samples of a stationary AR(1) series
    with variance sigma2 and lag-one correlation phi:

        sigma2/n [ (1 + phi)/(1 - phi) - 2 phi (1 - phi^n) / (n (1 - phi)^2) ],

    which tends to sigma2/n (1 + phi)/(1 - phi) for n >> 1/(1 - phi).
    (Sum of sigma2 phi^|i-j| over i, j, divided by n^2.)
    """
    asym = (1.0 + phi) / (1.0 - phi)
    return sigma2 / n * (asym - 2.0 * phi * (1.0 - phi ** n) / (n * (1.0 - phi) ** 2))
