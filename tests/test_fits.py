"""Flux-law fits: the profile-likelihood intervals of u_t and alpha cover the
truth at their nominal rate on synthetic data; the comparisons with the
original study, Bagnold and Ho et al. (analysis/fits.py)."""
import math

import numpy as np
import pandas as pd
import pytest

from analysis.fits import (compare_with_references, fit_all_forms, fit_flux_law, fit_points,
                           flux_model, point_sigma)
from analysis.feedback_laws import relative_half_width
from analysis.replicas import pool_bed_scatter, replica_points

# (A, u_t, alpha, u*): a log-like law with points below the threshold and a
# parabolic-like one with its points all above
LAWS = {"log-like": (3.0, 0.12, 2.0, np.linspace(0.05, 0.5, 12)),
        "parabolic-like": (1.0, 0.3, 3.0, np.linspace(0.05, 1.5, 12))}


def coverage(law, trials, seed, scale_errors):
    A, u_t, alpha, u = LAWS[law]
    truth = flux_model("power", u, A, u_t, alpha)
    err = 0.05 * truth + 0.002  # 5 % error bars plus a floor, as a sweep gives
    rng = np.random.default_rng(seed)
    hits = np.zeros(2)
    for _ in range(trials):
        fit = fit_flux_law(u, truth + rng.normal(size=len(u)) * err, err,
                           scale_errors=scale_errors)
        assert fit.ok
        for k, (name, value) in enumerate((("u_t", u_t), ("alpha", alpha))):
            lo, hi = fit.interval(name)
            hits[k] += lo <= value <= hi
    return hits / trials


def test_profile_interval_covers_at_its_nominal_rate():
    """Errors trusted as given: 200 trials, binomial sigma of a 95 % coverage
    sqrt(0.95 * 0.05 / 200) = 1.5 %, allowed 3 sigma either side."""
    cov = coverage("parabolic-like", 200, 1, scale_errors=False)
    assert np.all(np.abs(cov - 0.95) <= 0.046), cov


@pytest.mark.slow
@pytest.mark.parametrize("law", sorted(LAWS))
def test_profile_interval_coverage_long(law):
    """1000 trials (binomial sigma 0.69 %, 3 sigma 2.1 %).  Trusted errors:
    nominal.  Errors scaled by chi^2/dof when above 1 (the default): at least
    nominal, and not grossly wider (measured 97-98 % on 300 trials)."""
    cov = coverage(law, 1000, 2, scale_errors=False)
    assert np.all(np.abs(cov - 0.95) <= 0.021), cov
    cov = coverage(law, 1000, 3, scale_errors=True)
    assert np.all(cov >= 0.95 - 0.021) and np.all(cov <= 0.995), cov


@pytest.mark.slow
def test_replicas_to_fit_chain_covers():
    """The whole chain: 6 u* as in the default log sweep, 3 beds each with a
    15 % bed-to-bed scatter and 3 % run errors, replica means, the relative
    scatter pooled over the law, then the power-law fit.  The u_t and alpha
    intervals cover at least nominally (500 trials: binomial 3 sigma 2.9 %).
    Without the pooling (each point's own 2-degree-of-freedom error as the
    weight) they cover 90-92 % only (analysis/replicas.py notes)."""
    A, u_t, alpha = 7.5, 0.2, 2.0
    u = np.array([0.3, 0.35, 0.4, 0.45, 0.5, 0.6])
    truth = flux_model("power", u, A, u_t, alpha)
    rng = np.random.default_rng(21)
    hits, trials = np.zeros(2), 500
    for _ in range(trials):
        rows = [{"engine": "edmd", "profile": "log", "u_star": uu,
                 "Q_s": t * (1 + 0.15 * rng.normal()) + 0.03 * t * rng.normal(),
                 "Q_s_err": 0.03 * t} for uu, t in zip(u, truth) for _ in range(3)]
        points = pool_bed_scatter(replica_points(pd.DataFrame(rows)))
        fit = fit_points(points, forms=("power",))["power"]
        for k, (name, value) in enumerate((("u_t", u_t), ("alpha", alpha))):
            lo, hi = fit.interval(name)
            hits[k] += lo <= value <= hi
    assert np.all(hits / trials >= 0.95 - 0.029), hits / trials


@pytest.mark.slow
def test_the_chain_covers_with_an_intermittent_point():
    """As above on the default sweep's log u* (0.55 to 2.0): 3 beds a point, 5 %
    bed scatter, 2 % run errors, and at the lowest u* transport stops on each bed
    with probability 1/3 (Q = 0) and runs at 1.5 times the law on the others, so the
    mean over beds is the law.  With that point out of the pool (its own error as
    its weight) the intervals cover at least nominally (300 trials: binomial 3
    sigma 3.8 %; measured 99.7 %, over-covering as the notes say of a relative
    scatter that falls with Q), and alpha's is narrower than when that point inflates
    the pooled scatter (analysis/replicas.py notes): measured median relative half-width
    (analysis.feedback_laws.relative_half_width) 0.14 against 0.33."""
    A, u_t, alpha = 3.0, 0.1, 3.0
    u = np.array([0.55, 0.6, 0.7, 0.85, 1.0, 1.3, 1.6, 2.0])
    truth = flux_model("power", u, A, u_t, alpha)
    rng = np.random.default_rng(22)
    hits, trials, reach = np.zeros(2), 300, {True: [], False: []}
    for _ in range(trials):
        rows = []
        for k, (uu, t) in enumerate(zip(u, truth)):
            for _ in range(3):
                stops = k == 0 and rng.random() < 1 / 3
                q = 0.0 if stops else (1.5 if k == 0 else 1.0) * t * (1 + 0.05 * rng.normal())
                rows.append({"engine": "edmd", "profile": "log", "u_star": uu,
                             "Q_s": q + (0.0 if stops else 0.02 * t * rng.normal()),
                             "Q_s_err": 1e-3 if stops else 0.02 * t})
        points = replica_points(pd.DataFrame(rows))
        for rule in (True, False):
            pooled = pool_bed_scatter(points if rule else points.drop(columns="n_stopped"))
            fit = fit_points(pooled, forms=("power",))["power"]
            reach[rule].append(relative_half_width(fit["alpha"], *fit.interval("alpha")))
            if rule:
                for k, (name, value) in enumerate((("u_t", u_t), ("alpha", alpha))):
                    lo, hi = fit.interval(name)
                    hits[k] += lo <= value <= hi
    assert np.all(hits / trials >= 0.95 - 0.038), hits / trials
    assert np.median(reach[True]) < 0.75 * np.median(reach[False]), (
        np.median(reach[True]), np.median(reach[False]))


def test_interval_ends_are_where_the_profile_crosses_the_threshold():
    A, u_t, alpha, u = LAWS["log-like"]
    truth = flux_model("power", u, A, u_t, alpha)
    err = 0.05 * truth + 0.002
    q = truth + np.random.default_rng(5).normal(size=len(u)) * err
    fit = fit_flux_law(u, q, err)
    assert fit.delta_chi2 >= 3.8414  # chi^2_1 at 95 %, or more when scaled
    for name in fit.names:
        lo, hi = fit.interval(name)
        assert lo < fit[name] < hi
        # the definition: chi^2_profile - chi^2_min = Delta at both ends (to the
        # root finder's tolerance; the fine-grid profile is exact to < 0.01)
        assert fit.profile(name, [lo, hi]) - fit.chi2 == pytest.approx(
            [fit.delta_chi2] * 2, abs=0.02)
    # u_t and alpha strongly anti-correlated, and the u_t interval asymmetric
    assert fit.correlation("u_t", "alpha") < -0.7
    lo, hi = fit.interval("u_t")
    assert abs((hi - fit["u_t"]) - (fit["u_t"] - lo)) > 0.1 * (hi - lo)


def test_forms_are_ranked_by_aic():
    rng = np.random.default_rng(4)
    u = np.linspace(0.2, 1.5, 10)
    truth = flux_model("alpha3", u, 1.0, 0.3)
    err = 0.03 * truth + 1e-3
    fits = fit_all_forms(u, truth + rng.normal(size=len(u)) * err, err)
    # data made with alpha = 3: that form (or a free one) must beat Bagnold and Ho
    best = min(fits.values(), key=lambda f: f.aic)
    assert best.form in ("alpha3", "power", "crossover")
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
    with pytest.raises(ValueError, match="form = 'cubic'"):
        fit_flux_law(u, q, np.zeros(6), "cubic")


def test_interval_stops_at_a_bound_and_says_so():
    # a threshold at 0 (Bagnold-like data): u_t's interval ends at its bound 0
    u = np.linspace(0.2, 1.0, 8)
    truth = flux_model("power", u, 2.0, 0.0, 3.0)
    err = 0.05 * truth
    fit = fit_flux_law(u, truth + np.random.default_rng(6).normal(size=8) * err, err)
    lo, hi = fit.interval("u_t")
    assert fit.at_bound[1][0] and lo == 0.0 and hi > 0.0
    assert "bound of u_t lower" in fit.message
    row = fit.as_row()
    assert row["u_t_lo_at_bound"] and not row["u_t_hi_at_bound"]
    assert math.isnan(row["u_c"]) and row["alpha"] == fit["alpha"]


def test_comparison_with_the_original_study_bagnold_and_ho():
    rng = np.random.default_rng(7)
    # log profile, alpha = 2 exactly: the study's exponent is accepted, Bagnold's
    # u*^3 (no threshold) is rejected
    A, u_t, alpha, u = LAWS["log-like"]
    truth = flux_model("power", u, A, u_t, 2.0)
    err = 0.05 * truth + 0.002
    fits = fit_all_forms(u, truth + rng.normal(size=len(u)) * err, err)
    table = compare_with_references(fits, "log").set_index("reference")
    study = table.loc["original study (alpha = 2)"]
    assert study["in_interval"] and study["consistent"] and study["p_value"] > 0.05
    assert study["constraints"] == 1
    bagnold = table.loc["Bagnold 1941"]
    assert not bagnold["consistent"] and bagnold["p_value"] < 1e-3
    assert bagnold["constraints"] == 2
    assert "Ho et al. 2011" in table.index
    assert "original study (quadratic near threshold)" not in table.index
    # the interval and the likelihood-ratio test say the same thing
    assert study["in_interval"] == (study["delta_chi2"] <= fits["power"].delta_chi2)

    # parabolic, quadratic near the threshold and cubic beyond u - u_t = u_c = 1:
    # alpha = 3 alone is rejected, the crossover form resolves the quadratic range
    u = np.linspace(0.45, 2.0, 14)
    truth = flux_model("crossover", u, 2.0, 0.4, 1.0)
    err = 0.02 * truth + 1e-3
    fits = fit_all_forms(u, truth + rng.normal(size=len(u)) * err, err)
    table = compare_with_references(fits, "parabolic").set_index("reference")
    cross = table.loc["original study (quadratic near threshold)"]
    assert cross["consistent"] == True and cross["delta_aic"] <= 2.0  # noqa: E712
    assert 2.0 <= cross["exponent_lo"] < 2.2 < cross["exponent_hi"] < 3.0  # local exponents
    assert not table.loc["original study (alpha = 3)"]["consistent"]
    lo, hi = fits["crossover"].interval("u_c")
    assert lo < 1.0 < hi
    # a pure cubic law: no quadratic range resolved (None: neither shown nor excluded)
    truth = flux_model("alpha3", u, 1.0, 0.4)
    fits = fit_all_forms(u, truth + rng.normal(size=len(u)) * err, err)
    table = compare_with_references(fits, "parabolic").set_index("reference")
    assert pd.isna(table.loc["original study (quadratic near threshold)"]["consistent"])
    assert table.loc["original study (alpha = 3)"]["consistent"]


def test_fit_points_uses_the_fitted_points_and_the_pooled_errors():
    u = np.repeat([0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7], 3)
    truth = flux_model("power", u, 7.5, 0.2, 2.0)
    rng = np.random.default_rng(8)
    runs = pd.DataFrame({"engine": "edmd", "profile": "log", "u_star": u,
                         "Q_s": truth * (1 + 0.1 * rng.normal(size=len(u))),
                         "Q_s_err": 0.02 * truth, "exclude": ""})
    runs.loc[runs["u_star"] == 0.7, "exclude"] = "bed exhausted: 1.5 layers at rest"
    points = pool_bed_scatter(replica_points(runs))
    assert points["bed_scatter_rel"].iloc[0] == pytest.approx(0.1, abs=0.06)
    assert points["pooled_dof"].iloc[0] == 12  # 6 fitted points of 3 replicas
    fit = fit_points(points, forms=("power",))["power"]
    assert fit.n_points == 6  # the exhausted point is left out
    np.testing.assert_allclose(fit.sigma, point_sigma(points["Q_s"].iloc[:6].to_numpy(),
                                                      points["Q_s_err_fit"].iloc[:6].to_numpy()),
                               rtol=1e-12)
