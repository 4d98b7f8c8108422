"""The extrapolation of Q_s(t_contact) to hard grains, on synthetic data
with a known limit: exact recovery, unbiasedness and coverage."""
import math

import numpy as np
import pytest

from analysis.hard_limit import P_REJECT, extrapolate_hard_limit

T = np.array([0.005, 0.01, 0.02])  # t0: the durations the study will use
TRIALS = 4000


def _trials(truth, t, sigma, degree, seed):
    rng = np.random.default_rng(seed)
    values, errors, scaled = [], [], []
    for _ in range(TRIALS):
        q = truth(t) + rng.normal(size=len(t)) * sigma
        fit = extrapolate_hard_limit(t, q, sigma, degree)
        values.append(fit.value)
        errors.append(fit.error)
        scaled.append(fit.scaled)
    return np.array(values), np.array(errors), np.array(scaled)


def test_exact_data_give_the_limit_and_slope():
    fit = extrapolate_hard_limit(T, 10.0 - 80.0 * T, [0.1, 0.2, 0.3], degree=1)
    assert fit.value == pytest.approx(10.0, abs=1e-12)
    assert fit.coefficients[1] == pytest.approx(-80.0, rel=1e-10)
    assert fit.chi2 == pytest.approx(0.0, abs=1e-18) and fit.dof == 1 and not fit.scaled
    assert fit.predict(0.0) == pytest.approx(10.0)
    t5 = np.array([0.002, 0.005, 0.01, 0.02, 0.04])
    quad = extrapolate_hard_limit(t5, 4.0 + 30.0 * t5 - 900.0 * t5 ** 2, np.full(5, 0.05), 2)
    np.testing.assert_allclose(quad.coefficients, [4.0, 30.0, -900.0], rtol=1e-8)


def test_error_is_the_weighted_least_squares_one():
    """Equal errors s at t = (1, 2, 3): var(c_0) = s^2 sum t^2 / (n sum t^2 - (sum t)^2)
    = s^2 14 / 6 (the textbook intercept variance)."""
    fit = extrapolate_hard_limit([1.0, 2.0, 3.0], [5.0, 5.0, 5.0], [0.3, 0.3, 0.3], 1)
    assert fit.error == pytest.approx(0.3 * math.sqrt(14.0 / 6.0), rel=1e-12)


@pytest.mark.parametrize("sigma", [np.array([0.2, 0.3, 0.5]), np.array([0.4, 0.4, 0.4])])
def test_linear_limit_is_unbiased_and_its_error_bar_covers(sigma):
    """Linear truth, three points with known Gaussian errors: the 1-sigma bar
    holds the true limit in 68.27 % of trials and the 2-sigma bar in 95.45 %,
    up to the binomial noise of 4000 trials (3 sigma_b = 2.2 % and 1 %).  Birge's
    factor is applied in the P_REJECT = 5 % of trials whose chi^2 rejects the
    line, and can only turn misses into hits: coverage may rise by up to 5 %."""
    values, errors, scaled = _trials(lambda t: 10.0 - 80.0 * t, T, sigma, "auto", seed=11)
    limit_error = errors[~scaled].mean()
    assert abs(values.mean() - 10.0) < 4 * limit_error / math.sqrt(TRIALS)
    # the error bar is the spread of the estimates (their sample standard deviation,
    # itself known to 1.1 % from 4000 trials)
    assert limit_error == pytest.approx(values.std(), rel=0.035)
    assert scaled.mean() == pytest.approx(P_REJECT, abs=3 * math.sqrt(0.05 * 0.95 / TRIALS))
    for k, nominal in ((1, 0.6827), (2, 0.9545)):
        covered = np.mean(np.abs(values - 10.0) <= k * errors)
        noise = 3 * math.sqrt(nominal * (1 - nominal) / TRIALS)
        assert nominal - noise <= covered <= nominal + P_REJECT + noise


def test_quadratic_limit_covers():
    """Quadratic truth, five points, degree 2: the same coverage, and the
    linear fit of the same data is biased (its bar misses the truth often)."""
    t5 = np.array([0.002, 0.005, 0.01, 0.02, 0.04])
    sigma = np.full(5, 0.05)
    truth = lambda t: 4.0 + 30.0 * t - 900.0 * t ** 2  # noqa: E731
    values, errors, _ = _trials(truth, t5, sigma, 2, seed=5)
    covered = np.mean(np.abs(values - 4.0) <= errors)
    noise = 3 * math.sqrt(0.6827 * 0.3173 / TRIALS)
    assert 0.6827 - noise <= covered <= 0.6827 + P_REJECT + noise
    lin_values, lin_errors, _ = _trials(truth, t5, sigma, 1, seed=5)
    assert np.mean(np.abs(lin_values - 4.0) <= lin_errors) < 0.5


def test_auto_takes_the_quadratic_when_the_line_is_rejected():
    t5 = np.array([0.002, 0.005, 0.01, 0.02, 0.04])
    q = 4.0 + 30.0 * t5 - 900.0 * t5 ** 2
    fit = extrapolate_hard_limit(t5, q, np.full(5, 0.01), "auto")
    assert fit.degree == 2 and fit.value == pytest.approx(4.0, abs=1e-9)
    flat = extrapolate_hard_limit(t5, np.full(5, 4.0), np.full(5, 0.01), "auto")
    assert flat.degree == 1


@pytest.mark.parametrize("t,q,err,degree,text", [
    ([0.01, 0.02], [1, 2], [0.1, 0.1], "auto", "at least 3"),
    ([0.0, 0.01, 0.02], [1, 2, 3], [0.1] * 3, 1, "t_contact"),
    ([0.01, 0.02, 0.03], [1, 2, 3], [0.1, 0.0, 0.1], 1, "errors"),
    ([0.01, 0.02, 0.03], [1, math.nan, 3], [0.1] * 3, 1, "Q_s"),
    ([0.01, 0.02, 0.03], [1, 2, 3], [0.1] * 3, 2, "at least 4"),
    ([0.01, 0.01, 0.02], [1, 2, 3], [0.1] * 3, 1, "distinct"),
    ([0.01, 0.02, 0.03], [1, 2, 3], [0.1] * 3, 3, "degree"),
    ([0.01, 0.02, 0.03], [1, 2], [0.1] * 3, 1, "length"),
])
def test_bad_input_is_refused(t, q, err, degree, text):
    with pytest.raises(ValueError, match=text):
        extrapolate_hard_limit(t, q, err, degree)
