"""Replica means: the error bar holds the bed-to-bed scatter, and its Student-t
interval covers the true mean at its nominal rate, on AR(1) series around bed
means drawn from a normal of known spread (analysis/replicas.py)."""
import math

import numpy as np
import pandas as pd
import pytest
from scipy import signal

from analysis.replicas import combine_replicas, pool_bed_scatter, replica_points
from analysis.stats import ar1_mean_variance, correlated_mean


def ar1(rng, n_series, length, phi, sd):
    """Stationary AR(1) series of variance sd^2 and lag-one correlation phi."""
    noise = rng.normal(size=(n_series, length)) * sd * math.sqrt(1 - phi ** 2)
    noise[:, 0] = rng.normal(size=n_series) * sd  # start in the stationary state
    return signal.lfilter([1.0], [1.0, -phi], noise, axis=1)


def coverage(rng, trials, n, bed_sd, phi=0.9, sd=1.0, length=2000, mu=5.0):
    """Share of trials whose replica interval covers mu, and of those whose
    interval from the first run's own error alone (what one run reports) does."""
    hits = single = 0
    for _ in range(trials):
        beds = mu + bed_sd * rng.normal(size=n)
        series = beds[:, None] + ar1(rng, n, length, phi, sd)
        est = [correlated_mean(x) for x in series]
        r = combine_replicas([e.mean for e in est], [e.error for e in est])
        lo, hi = r.interval(0.95)
        hits += lo <= mu <= hi
        single += abs(est[0].mean - mu) <= 1.96 * est[0].error
    return hits / trials, single / trials


def test_exact_small_cases():
    # scatter larger than the runs' errors: s^2 = 1, error = sqrt(1/3)
    r = combine_replicas([1.0, 2.0, 3.0], [0.1, 0.1, 0.1])
    assert r.mean == 2.0 and r.error == pytest.approx(math.sqrt(1 / 3), rel=1e-12)
    assert r.bed_scatter == pytest.approx(math.sqrt(1 - 0.01), rel=1e-12)
    assert r.dof == 2 and r.complete
    assert r.interval()[1] - 2.0 == pytest.approx(4.302653 * math.sqrt(1 / 3), rel=1e-6)
    # scatter below the runs' errors: the floor <e^2>/n holds, sigma_b = 0
    r = combine_replicas([1.0, 2.0, 3.0], [2.0, 2.0, 2.0])
    assert r.error == pytest.approx(math.sqrt(4 / 3), rel=1e-12) and r.bed_scatter == 0.0
    assert "runs' errors" in r.note
    # unequal errors: <e^2> is their mean square
    r = combine_replicas([0.0, 0.0], [3.0, 4.0])
    assert r.within_error == pytest.approx(math.sqrt(12.5 / 2), rel=1e-12)
    assert r.error == r.within_error and r.t_factor() == pytest.approx(12.7062, rel=1e-5)


def test_one_replica_is_not_called_complete():
    r = combine_replicas([0.7], [0.05])
    assert not r.complete and r.dof == 0 and r.error == 0.05
    assert r.interval() == (-math.inf, math.inf)
    assert "not measured" in r.note
    with pytest.raises(ValueError, match="differ in length"):
        combine_replicas([1.0, 2.0], [0.1])
    assert combine_replicas([], []).n == 0


def test_replica_interval_covers_at_its_nominal_rate():
    """Bed scatter 10x the runs' own errors (as in the sweep: replicas scatter by
    15-33 % against errors of 2-4 %).  400 trials of 3 replicas: the binomial
    sigma of a 95 % coverage is sqrt(0.95 * 0.05 / 400) = 1.1 %; allowed 3 sigma
    either side.  One run's own error bar covers far less often: that is the
    defect the replicas fix."""
    rng = np.random.default_rng(11)
    sd, phi, length = 1.0, 0.9, 2000
    run_error = math.sqrt(ar1_mean_variance(sd ** 2, phi, length))  # 0.097
    cov, single = coverage(rng, 400, 3, bed_sd=10 * run_error, phi=phi, sd=sd, length=length)
    assert 0.95 - 0.033 <= cov <= 0.95 + 0.033
    assert single < 0.4  # nominal 0.95: misses the bed scatter (expected about 0.16)


def test_replica_interval_without_bed_scatter_is_not_too_narrow():
    """sigma_b = 0: the floor of the runs' own errors keeps the interval at
    least nominal (3 sigma binomial tolerance below 95 %, 400 trials)."""
    rng = np.random.default_rng(12)
    cov, single = coverage(rng, 400, 3, bed_sd=0.0)
    assert cov >= 0.95 - 0.033
    # one run's error alone is then right, up to Sokal's slight underestimate
    assert single >= 0.95 - 0.033 - 0.02


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 3, 5])
@pytest.mark.parametrize("ratio", [0.0, 1.0, 3.0, 10.0])
def test_replica_coverage_over_replica_counts_and_spreads(n, ratio):
    """2000 trials each (binomial sigma 0.49 %, 3 sigma = 1.5 %): at least
    nominal everywhere; nominal when the bed scatter dominates and n >= 3.  The
    floor makes it conservative otherwise (measured: 1000 trials, n = 3, about
    1.00 / 1.00 / 0.98 / 0.96 for ratios 0 / 1 / 3 / 10; n = 2 stays near 1.0
    up to ratio 3 and 0.98 at 10, since s^2 with one degree of freedom falls
    below the floor often)."""
    rng = np.random.default_rng(100 + 10 * n + int(ratio))
    run_error = math.sqrt(ar1_mean_variance(1.0, 0.9, 2000))
    cov, _ = coverage(rng, 2000, n, bed_sd=ratio * run_error)
    assert cov >= 0.95 - 0.015
    if ratio >= 10.0 and n >= 3:
        assert cov <= 0.95 + 0.015


def test_replica_points_table():
    runs = pd.DataFrame({
        "engine": ["edmd"] * 7, "profile": ["log"] * 7,
        "u_star": [0.4, 0.4, 0.4, 0.5, 0.5, 0.6, 0.6],
        "Q_s": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, np.nan],
        "Q_s_err": [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, np.nan],
        "exclude": ["", "", "not saturated", "bed exhausted: 1.2 layers at rest", "", "", ""]})
    t = replica_points(runs).set_index("u_star")
    # 0.4: two replicas count, the third is left out and said so
    assert t.loc[0.4, "n_replicas"] == 2 and t.loc[0.4, "n_runs"] == 3
    assert t.loc[0.4, "Q_s"] == 1.5 and t.loc[0.4, "excluded"] == ""
    assert "not saturated (1 of 3)" in t.loc[0.4, "note"]
    assert t.loc[0.4, "Q_s_err"] == pytest.approx(math.sqrt(0.5 / 2))
    # 0.5: one usable replica of two: excluded with the reason, still shown (both runs)
    assert t.loc[0.5, "excluded"].startswith("bed exhausted: 1.2 layers at rest (1 of 2)")
    assert "1 usable, 2 needed" in t.loc[0.5, "excluded"] and t.loc[0.5, "Q_s"] == 4.5
    # 0.6: a run without a value is left out by itself
    assert "no Q_s (1 of 2)" in t.loc[0.6, "excluded"] and t.loc[0.6, "n_replicas"] == 1
    assert not t.loc[0.6, "complete"] and t.loc[0.6, "Q_s_hi"] == math.inf
    with pytest.raises(ValueError, match="lack the columns"):
        replica_points(runs.drop(columns="Q_s_err"))


def test_pooled_relative_bed_scatter_exact():
    """Two points of 3 replicas: s^2 = 1 and 12 about means 2 and 12, runs' errors
    0.1 and 1: c^2 = [2 (1 - 0.01) / 4 + 2 (12 - 1) / 144] / 4; a single replica
    at u* = 0.6 takes no part but gets its fit error from c; another law is
    pooled apart."""
    runs = pd.DataFrame({
        "engine": ["edmd"] * 7 + ["liggghts"] * 2, "profile": "log",
        "u_star": [0.4] * 3 + [0.5] * 3 + [0.6] + [0.4] * 2,
        "Q_s": [1.0, 2.0, 3.0, 10.0, 10.0, 16.0, 20.0, 1.0, 1.0],
        "Q_s_err": [0.1] * 3 + [1.0] * 3 + [2.0] + [0.1] * 2})
    pts = pool_bed_scatter(replica_points(runs, min_replicas=1)).set_index(["engine", "u_star"])
    c2 = (2 * 0.99 / 4 + 2 * 11 / 144) / 4
    e = pts.loc["edmd"]
    assert e["bed_scatter_rel"].tolist() == pytest.approx([math.sqrt(c2)] * 3, rel=1e-12)
    assert e["pooled_dof"].tolist() == [4, 4, 4]
    assert e["Q_s_err_fit"].tolist() == pytest.approx(
        [math.sqrt((c2 * 4 + 0.01) / 3), math.sqrt((c2 * 144 + 1) / 3),
         math.sqrt(c2 * 400 + 4)], rel=1e-12)
    lig = pts.loc[("liggghts", 0.4)]
    assert lig["bed_scatter_rel"] == 0.0 and lig["Q_s_err_fit"] == pytest.approx(0.1 / math.sqrt(2))
    # a point at the threshold (flux below 5 times its runs' errors) stays out of
    # the pool: (s^2 - <e^2>) / m^2 = (3e-8 - 1e-6) / 1e-8 would drown the rest
    near = pd.DataFrame({"engine": "edmd", "profile": "log", "u_star": [0.3] * 3,
                         "Q_s": [0.0, 0.0, 3e-4], "Q_s_err": [1e-3] * 3})
    pts = pool_bed_scatter(replica_points(pd.concat([runs.iloc[:6], near])))
    assert pts["bed_scatter_rel"].iloc[0] == pytest.approx(math.sqrt(c2), rel=1e-12)


def test_an_intermittent_point_stays_out_of_the_pool_and_keeps_its_own_error():
    """Transport stopped on one bed of three (Q = 0 beside 0.35 and 0.38, as on
    LIGGGHTS' log law at u* = 0.55): that point's (s^2 - <e^2>) / m^2 = 0.76 would
    raise the pooled c^2 of the two well-measured points above, 2 (1 - 0.01) / 4 and
    2 (12 - 1) / 144 over 4 degrees of freedom, by 0.76 * 2 / 6 on 6.  It stays out,
    and its fit error is its own, sqrt(s^2 / 3), larger than the pooled one."""
    runs = pd.DataFrame({
        "engine": "edmd", "profile": "log", "u_star": [0.4] * 3 + [0.5] * 3 + [0.3] * 3,
        "Q_s": [1.0, 2.0, 3.0, 10.0, 10.0, 16.0, 0.0, 0.35, 0.38],
        "Q_s_err": [0.1] * 3 + [1.0] * 3 + [0.01] * 3})
    pts = pool_bed_scatter(replica_points(runs)).set_index("u_star")
    assert pts["n_stopped"].tolist() == [1, 0, 0]
    assert "transport stopped on 1 of 3 beds" in pts.loc[0.3, "note"]
    c2 = (2 * 0.99 / 4 + 2 * 11 / 144) / 4
    assert pts["bed_scatter_rel"].tolist() == pytest.approx([math.sqrt(c2)] * 3, rel=1e-12)
    own = math.sqrt(np.var([0.0, 0.35, 0.38], ddof=1) / 3)
    assert pts.loc[0.3, "Q_s_err_fit"] == pytest.approx(own, rel=1e-12)
    assert own > math.sqrt((c2 * pts.loc[0.3, "Q_s"] ** 2 + 1e-4) / 3)
