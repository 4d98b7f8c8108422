"""Flux-law fits recover u_t and alpha from synthetic data with noise."""
import numpy as np
import pytest

from analysis.fits import fit_all_forms, fit_flux_law, flux_model


@pytest.mark.parametrize("A, u_t, alpha, u_max", [(3.0, 0.12, 2.0, 0.5), (1.0, 0.3, 3.0, 1.5)])
def test_power_law_recovers_threshold_and_exponent(A, u_t, alpha, u_max):
    rng = np.random.default_rng(3)
    u = np.linspace(0.05, u_max, 12)
    truth = flux_model("power", u, A, u_t, alpha)
    err = 0.05 * truth + 0.002  # 5 % error bars plus a floor, as a sweep gives
    hits_ut = hits_alpha = 0
    trials = 100
    for _ in range(trials):
        q = truth + rng.normal(size=len(u)) * err
        fit = fit_flux_law(u, q, err)
        assert fit.ok
        lo, hi = fit.interval("u_t")
        hits_ut += lo <= u_t <= hi
        lo, hi = fit.interval("alpha")
        hits_alpha += lo <= alpha <= hi
    # 95 % intervals; widened when chi2/dof > 1, so at least nominal: with 100
    # trials the binomial sigma is 2.2 %, allowed 3 sigma below 95 %.
    assert hits_ut >= 88 and hits_alpha >= 88
    # one noiseless-enough fit: 1 % error bars give u_t and alpha to a few %
    err = 0.01 * truth + 1e-4
    fit = fit_flux_law(u, truth + rng.normal(size=len(u)) * err, err)
    assert fit["u_t"] == pytest.approx(u_t, abs=3 * fit.error("u_t"))
    assert fit["alpha"] == pytest.approx(alpha, abs=3 * fit.error("alpha"))
    assert fit.error("alpha") < 0.1 * alpha


def test_forms_are_ranked_by_aic():
    rng = np.random.default_rng(4)
    u = np.linspace(0.2, 1.5, 10)
    truth = flux_model("alpha3", u, 1.0, 0.3)
    err = 0.03 * truth + 1e-3
    fits = fit_all_forms(u, truth + rng.normal(size=len(u)) * err, err)
    # data made with alpha = 3: that form (or the free one) must beat Bagnold and Ho
    best = min(fits.values(), key=lambda f: f.aic)
    assert best.form in ("alpha3", "power")
    assert fits["bagnold"].aic > fits["alpha3"].aic + 10
    assert fits["ho"].aic > fits["alpha3"].aic + 10


def test_points_without_transport_and_too_few_points():
    u = np.array([0.05, 0.1, 0.2, 0.3, 0.4, 0.5])
    q = np.array([0.0, 0.0, 0.16, 0.64, 1.44, 2.56])  # 4 (u - 0.1)^2 exactly
    fit = fit_flux_law(u, q, np.zeros(6))  # zero error bars: the floor takes over
    assert fit.ok and fit["u_t"] == pytest.approx(0.1, abs=1e-3)
    assert fit["alpha"] == pytest.approx(2.0, abs=1e-2)
    few = fit_flux_law(u[:3], q[:3], np.zeros(3))
    assert not few.ok and "too few" in few.message
