"""The saturation detector on synthetic flux series: an AR(1) plateau of known
mean mu, standard deviation sigma and lag-one correlation phi (so a known
correlation time), after an exponential transient mu - B exp(-t/T).
"""
import math

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from analysis.saturation import continuation_plan, detect_saturation
from analysis.stats import ar1_mean_variance

MU, SIGMA, PHI, DT = 2.0, 0.3, 0.9, 0.5  # g = (1+phi)/(1-phi) = 19 samples


def series(n, rng, T, B=1.5, k=1):
    e = rng.normal(size=(k, n)) * SIGMA * math.sqrt(1 - PHI ** 2)
    x0 = rng.normal(size=k) * SIGMA
    x = lfilter([1.0], [1.0, -PHI], e, axis=1, zi=(PHI * x0)[:, None])[0]
    t = np.arange(n) * DT
    return t, MU + x - B * np.exp(-t / T)


def test_flat_zero_flux_is_saturated_at_zero():
    t = np.arange(100) * DT
    s = detect_saturation(t, np.zeros(100))
    assert s.saturated and s.mean == 0.0 and s.error == 0.0


def test_transient_cut_and_error_bar_coverage():
    rng = np.random.default_rng(10)
    n, k, T = 4000, 300, 50.0  # transient 100 samples, run 2000 t0
    t, q = series(n, rng, T, k=k)
    results = [detect_saturation(t, x) for x in q]
    assert all(r.saturated for r in results)
    # The transient falls below the error bar (~0.02) after T ln(1.5/0.02) = 4.3 T;
    # the cut must come after most of it (> 2 T) and keep most of the run.
    t_sat = np.array([r.t_sat for r in results])
    assert np.median(t_sat) > 2 * T and np.max(t_sat) < 0.75 * t[-1]
    z = np.array([(r.mean - MU) / r.error for r in results])
    # Coverage at 1 and 2 sigma: binomial sigma 2.7 % and 1.2 % for k = 300; the
    # estimated error is noisy (~10 %) and the cut leaves a small bias, each
    # costing about 1 %: allowed 3 binomial sigma plus 2 %.
    assert np.mean(np.abs(z) < 1) == pytest.approx(0.683, abs=3 * 0.027 + 0.02)
    assert np.mean(np.abs(z) < 2) == pytest.approx(0.954, abs=3 * 0.012 + 0.02)
    # Size: the plateau's error against sigma^2/n_p (1+phi)/(1-phi) with n_p its
    # length (exact finite-n AR(1) variance); average over 300 runs of an
    # estimate good to ~10 % each: allowed 5 %.
    ratio = [r.error / math.sqrt(ar1_mean_variance(SIGMA ** 2, PHI, n - r.index))
             for r in results]
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.05)
    # The correlation time: tau_int = g dt / 2 = 19 * 0.5 / 2 = 4.75 t0, to 10 %.
    assert np.median([r.tau_int for r in results]) == pytest.approx(4.75, rel=0.1)


def test_stationary_series_is_not_flagged():
    rng = np.random.default_rng(11)
    t, q = series(4000, rng, T=1.0, B=0.0, k=100)
    flagged = sum(not detect_saturation(t, x).saturated for x in q)
    # Each criterion is a >= 3 sigma test; allowed: 3 false alarms in 100.
    assert flagged <= 3


def test_slow_transient_is_flagged_and_extra_time_suffices():
    rng = np.random.default_rng(12)
    T, n = 1000.0, 4000  # relaxation time half the run (2000 t0)
    flagged, enough = 0, 0
    trials = 12
    for _ in range(trials):
        t, q = series(n, rng, T)
        s = detect_saturation(t, q[0])
        flagged += not s.saturated
        assert s.reasons and s.extra_time > 0 or s.saturated
        t2, q2 = series(int(round(s.needed_duration / DT)), rng, T)
        s2 = detect_saturation(t2, q2[0])
        enough += s2.saturated and abs(s2.mean - MU) < 3 * s2.error
    assert flagged == trials
    # The advice rests on a fitted relaxation time, uncertain by ~10 % from a run
    # that shows only 2 T of it: most (not all) extended runs saturate.
    assert enough >= 0.6 * trials


def test_too_short_series_is_flagged_with_the_time_to_go():
    rng = np.random.default_rng(13)
    flagged, extras = 0, []
    trials = 50
    for _ in range(trials):
        t, q = series(100, rng, T=1.0, B=0.0)  # 100 samples = 5 independent ones
        s = detect_saturation(t, q[0])
        if not s.saturated:
            flagged += 1
            assert any("independent samples" in r for r in s.reasons)
            extras.append(s.extra_time)
    # g estimated from a series only ~10 correlation times long is biased low
    # (Sokal's window sees too little of the correlation), so such a run
    # passes as saturated now and then: measured 65-70 % flagged; allowed 50 %.
    assert flagged >= 0.5 * trials
    # 20 independent samples need 20 g dt = 190 t0: about 140 t0 more than the
    # 50 t0 run; the low-biased g makes the advice shorter, so: 20..300 t0.
    assert 20 < np.median(extras) < 300


def test_settling_bed_below_flux_tolerance_is_at_rest():
    # a bed whose last grains settle: Q ~ 1e-6 exp(-t/20) plus 1e-8 noise, far
    # below flux_tolerance = 1e-4 (1 % of one grain's flux in a 40 d box)
    rng = np.random.default_rng(14)
    t = np.arange(240) * 0.25
    q = 1e-6 * np.exp(-t / 20) + 1e-8 * rng.normal(size=len(t))
    s = detect_saturation(t, q)
    assert s.saturated and abs(s.mean) < 1e-6


def test_continuation_plan_for_replicas():
    runs = pd.DataFrame({
        "engine": "edmd", "profile": "log",
        "u_star": [0.4, 0.4, 0.4, 0.5, 0.5, 0.6, 0.7],
        "duration": [120.0, 120.0, 120.0, 120.0, 300.0, 120.0, 120.0],
        "saturated": [True, False, False, False, False, False, False],
        "extra_time": [0.0, 30.0, 80.0, 400.0, 50.0, float("nan"), 60.0],
        "bed_exhausted": [False] * 6 + [True]})
    plan = continuation_plan(runs, max_duration=300.0, round_to=0.25)
    # u* = 0.4: the saturated replica stays; both others go to the longest request, 200 t0
    assert plan["continue_by"].tolist()[:3] == [0.0, 80.0, 80.0]
    assert plan["new_duration"].tolist()[:3] == [120.0, 200.0, 200.0]
    assert plan["continuation"].tolist()[:3] == ["saturated", "continue", "continue"]
    # u* = 0.5: asked 520 t0, capped at 300; the replica already at 300 stays, said so
    assert plan.loc[3, "continue_by"] == 180.0 and "capped" in plan.loc[3, "continuation"]
    assert plan.loc[4, "continue_by"] == 0.0
    assert plan.loc[4, "continuation"].startswith("at the cap: left unsaturated")
    assert plan.loc[5, "continuation"] == "no verdict" and plan.loc[5, "continue_by"] == 0.0
    assert plan.loc[6, "continuation"] == "bed exhausted: not continued"
    # rounding to the output interval: 30.1 t0 more becomes 30.25
    one = runs.iloc[[1]].assign(extra_time=30.1)
    assert continuation_plan(one, 300.0, round_to=0.25)["continue_by"].iloc[0] == 30.25
    with pytest.raises(ValueError, match="max_duration = 0"):
        continuation_plan(runs, 0.0)


def test_time_to_a_relative_error_on_white_noise():
    """White noise of mean 1 and standard deviation 0.5, one sample per unit
    time: the error of the mean after n samples is 0.5 / sqrt(n), 5 % at
    n = 100.  The estimate (its own error bar is uncertain by about 1/sqrt(2 n)
    relative, and the crossing is where it stays below) lands within 30 %."""
    from analysis.saturation import time_to_relative_error
    rng = np.random.default_rng(3)
    found = []
    for _ in range(20):
        q = 1.0 + 0.5 * rng.normal(size=2000)
        t = np.arange(2000.0)
        found.append(time_to_relative_error(t, q, 0.05, t_sat=0.0))
    assert np.median(found) == pytest.approx(100, rel=0.3)
    # a run too short never gets there
    q = 1.0 + 0.5 * rng.normal(size=50)
    assert math.isnan(time_to_relative_error(np.arange(50.0), q, 0.05, t_sat=0.0))
