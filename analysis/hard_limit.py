"""The hard-sphere limit of the soft engine: Q_s(t_contact) extrapolated to 0.

LIGGGHTS' grains are soft: a binary contact lasts t_contact.  Measured at
three or more t_contact values (each with its converged time step), the
saturated flux is fitted by weighted least squares with a polynomial in
t_contact,
    Q_s(t) = c_0 + c_1 t (+ c_2 t^2),
and c_0 is the hard limit that event-driven hard grains should reproduce
where softness is the only difference left.  The leading correction is
linear: at fixed restitution the contact law is scale-free, so softness
enters through ratios such as (impact speed x t_contact) / d (how far grains
slide past each other while in contact; pycoupling.impacts' normal_rotation)
and t_contact / (time between collisions), both proportional to t_contact.

Errors.  The weights are 1 / err_i^2 with err_i the standard errors of Q_s
(autocorrelation-aware, analysis.saturation); c_0's error is the square root
of its variance in (X^T W X)^-1.  The fit's chi^2 tests the form: when its
p-value is below P_REJECT the error is multiplied by sqrt(chi^2 / dof)
(Birge's ratio), and ``scaled`` says so.  With degree='auto' the linear form
is used unless its chi^2 rejects it and there are enough points for a
quadratic (dof >= 1), whose chi^2 is then tested the same way.
Pure functions of arrays; nothing here knows about engines.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2 as chi2_distribution

#: p-value of the fit's chi^2 below which its form is rejected
P_REJECT = 0.05
MIN_POINTS = 3


@dataclass(frozen=True)
class HardLimit:
    """Q_s at t_contact -> 0 and how it was obtained.

    value, error: c_0 and its standard error (scaled when the fit's form was
    rejected); degree: of the polynomial in t_contact; coefficients: c_0..c_k;
    covariance: of the coefficients from the given errors (unscaled); chi2,
    dof, p_value: of the fit (p_value NaN when dof = 0); scaled: the error
    includes Birge's factor sqrt(chi2 / dof).
    """
    value: float
    error: float
    degree: int
    coefficients: np.ndarray
    covariance: np.ndarray
    chi2: float
    dof: int
    p_value: float
    scaled: bool

    def predict(self, t_contact) -> np.ndarray:
        """The fitted Q_s at t_contact."""
        t = np.asarray(t_contact, float)
        return sum(c * t ** k for k, c in enumerate(self.coefficients))

    def as_dict(self) -> dict:
        return {"Q_s_hard": self.value, "Q_s_hard_err": self.error, "degree": self.degree,
                "coefficients": [float(c) for c in self.coefficients], "chi2": self.chi2,
                "dof": self.dof, "p_value": self.p_value, "error_scaled": self.scaled}


def _check(t, q, err, degree) -> None:
    if not (len(t) == len(q) == len(err)):
        raise ValueError(f"t_contact, Q_s and errors differ in length "
                         f"({len(t)}, {len(q)}, {len(err)})")
    if len(t) < MIN_POINTS:
        raise ValueError(f"{len(t)} contact durations given: at least {MIN_POINTS} are needed "
                         "to extrapolate to t_contact -> 0 with an error")
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ValueError(f"t_contact = {t.tolist()}: every value must be a finite number > 0")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"Q_s = {q.tolist()}: every value must be finite")
    if not np.all(np.isfinite(err)) or np.any(err <= 0):
        raise ValueError(f"Q_s errors = {err.tolist()}: every value must be a finite number > 0")
    if degree not in ("auto", 1, 2):
        raise ValueError(f"degree = {degree!r} is not allowed: 1, 2 or 'auto'")
    k = 1 if degree == "auto" else degree
    if len(np.unique(t)) < k + 2:
        raise ValueError(f"{len(np.unique(t))} distinct t_contact values: a degree-{k} fit with "
                         f"a chi^2 test needs at least {k + 2}")


def _fit(t: np.ndarray, q: np.ndarray, err: np.ndarray, degree: int) -> HardLimit:
    X = np.vander(t, degree + 1, increasing=True)
    w = 1.0 / err ** 2
    normal = X.T @ (w[:, None] * X)
    covariance = np.linalg.inv(normal)
    coefficients = covariance @ (X.T @ (w * q))
    residuals = (q - X @ coefficients) / err
    chi2 = float(residuals @ residuals)
    dof = len(t) - (degree + 1)
    p_value = float(chi2_distribution.sf(chi2, dof)) if dof > 0 else math.nan
    error = math.sqrt(covariance[0, 0])
    scaled = dof > 0 and p_value < P_REJECT
    if scaled:
        error *= math.sqrt(chi2 / dof)
    return HardLimit(float(coefficients[0]), error, degree, coefficients, covariance, chi2,
                     dof, p_value, scaled)


def limit_weights(t_contact, q_s_err, degree: int) -> np.ndarray:
    """The hard limit as a linear estimator: c_0 = sum_k a_k Q_k, with a the
    first row of (X^T W X)^-1 X^T W for the weights W = 1 / err^2 and the
    polynomial of that degree.  A quantity that shares the measurements with
    c_0 (such as c_0 / Q_s(t) at one of the fitted durations) needs them for
    its error."""
    t = np.asarray(t_contact, float).ravel()
    err = np.asarray(q_s_err, float).ravel()
    X = np.vander(t, int(degree) + 1, increasing=True)
    w = 1.0 / err ** 2
    return (np.linalg.inv(X.T @ (w[:, None] * X)) @ (X.T * w))[0]


def extrapolate_hard_limit(t_contact, q_s, q_s_err, degree: int | str = "auto") -> HardLimit:
    """Q_s(t_contact) measured at three or more durations (any unit of time;
    the coefficients are in that unit), extrapolated to t_contact -> 0 (see
    the module docstring).  degree: 1 (linear), 2 (quadratic) or 'auto'.
    Raises ValueError for fewer than three points, non-positive durations or
    errors, or too few distinct durations for the degree."""
    t = np.asarray(t_contact, float).ravel()
    q = np.asarray(q_s, float).ravel()
    err = np.asarray(q_s_err, float).ravel()
    _check(t, q, err, degree)
    if degree != "auto":
        return _fit(t, q, err, int(degree))
    linear = _fit(t, q, err, 1)
    if not linear.scaled or len(np.unique(t)) < 4:
        return linear
    quadratic = _fit(t, q, err, 2)
    # the quadratic is taken when it is not rejected itself, or fits better per dof
    if not quadratic.scaled or quadratic.chi2 / quadratic.dof < linear.chi2 / linear.dof:
        return quadratic
    return linear
