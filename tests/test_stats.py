"""Error bars of correlated means against the exact AR(1) result.

For x_t = phi x_{t-1} + e_t with Var(x) = sigma^2 the variance of the mean of
n samples is sigma^2/n (1+phi)/(1-phi) for n >> 1/(1-phi); the exact finite-n
value is ``ar1_mean_variance`` (used below, it differs by ~2 phi/(n (1-phi)^2)
relative, 0.9 % at phi = 0.9, n = 20000).
"""
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from analysis.stats import (ar1_mean_variance, autocorrelation, blocking_error,
                            correlated_mean, integrated_autocorrelation_time)


def ar1(phi, n, k, rng, sigma=1.0):
    """k stationary AR(1) series of length n with variance sigma^2."""
    e = rng.normal(size=(k, n)) * sigma * math.sqrt(1 - phi ** 2)
    x0 = rng.normal(size=k) * sigma
    return lfilter([1.0], [1.0, -phi], e, axis=1, zi=(phi * x0)[:, None])[0]


def test_ar1_mean_variance_formula_against_brute_force():
    # sum_ij phi^|i-j| / n^2, exactly
    phi, n = 0.7, 50
    i = np.arange(n)
    brute = np.sum(phi ** np.abs(i[:, None] - i[None, :])) / n ** 2
    assert ar1_mean_variance(1.0, phi, n) == pytest.approx(brute, rel=1e-12)


def test_autocorrelation_of_ar1_is_phi_to_the_lag():
    rng = np.random.default_rng(0)
    x = ar1(0.8, 200_000, 1, rng)[0]
    rho = autocorrelation(x)
    # each rho(t) is uncertain by about sqrt((1+phi^2)/(1-phi^2)/n) = 0.005
    assert rho[0] == 1.0
    np.testing.assert_allclose(rho[1:6], 0.8 ** np.arange(1, 6), atol=0.02)


def test_constant_series_has_zero_error():
    est = correlated_mean(np.full(100, 3.0))
    assert est.mean == 3.0 and est.error == 0.0
    assert blocking_error(np.full(100, 3.0))[:2] == (3.0, 0.0)


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.9])
def test_error_bar_size_against_ar1_formula(phi):
    rng = np.random.default_rng(1)
    n, k = 20_000, 100
    series = ar1(phi, n, k, rng, sigma=2.0)
    exact = math.sqrt(ar1_mean_variance(4.0, phi, n))
    sokal = np.array([correlated_mean(x).error for x in series])
    block = np.array([blocking_error(x)[1] for x in series])
    # Sokal: each estimate's relative spread is about sqrt((2M+1)/n) / 2 plus the
    # variance's own, measured <= 5 % at phi = 0.9; the mean of 100 is then good
    # to 0.5 %; its known bias (window truncation, sample mean) is below 1 %.
    # Allowed: 3 %.
    assert sokal.mean() / exact == pytest.approx(1.0, abs=0.03)
    # Blocking: noisier (<= 9 % each, the chosen level has few blocks) and biased
    # low by up to ~3 % (the plateau is reached from below).  Allowed: 5 %.
    assert block.mean() / exact == pytest.approx(1.0, abs=0.05)
    # g = 2 tau_int -> (1+phi)/(1-phi); same tolerance as the error squared (6 %).
    g = np.mean([2 * integrated_autocorrelation_time(x) for x in series[:20]])
    assert g == pytest.approx(max(1.0, (1 + phi) / (1 - phi)), rel=0.06)


def test_error_bar_covers_the_truth_at_the_stated_rate():
    rng = np.random.default_rng(2)
    n, k, phi, mu = 4000, 600, 0.9, 1.5
    series = mu + ar1(phi, n, k, rng, sigma=0.5)
    est = [correlated_mean(x) for x in series]
    z = np.array([(e.mean - mu) / e.error for e in est])
    # Nominal coverage 68.3 % (1 sigma) and 95.4 % (2 sigma); binomial standard
    # deviations with k = 600: 1.9 % and 0.85 %.  The estimated error is itself
    # noisy (~10 % here) which lowers coverage by about 1 %; allowed: 3
    # binomial sigma plus 1 %.
    assert np.mean(np.abs(z) < 1) == pytest.approx(0.683, abs=3 * 0.019 + 0.01)
    assert np.mean(np.abs(z) < 2) == pytest.approx(0.954, abs=3 * 0.0085 + 0.01)
