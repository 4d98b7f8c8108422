"""Flux laws Q_s(u*): weighted least-squares fits with confidence intervals.

Forms (u in sqrt(g d), Q in mean-grain masses per t0 per d):

- ``power``:   Q = A max(u - u_t, 0)^alpha        (free A, u_t, alpha)
- ``alpha2``:  Q = A max(u - u_t, 0)^2            (the original study, logarithmic profile)
- ``alpha3``:  Q = A max(u - u_t, 0)^3            (the original study, parabolic profile)
- ``bagnold``: Q = A u^3                          (Bagnold 1941)
- ``ho``:      Q = A max(u^2 - u_t^2, 0)          (Ho et al., PRL 106, 094501, 2011)

Weights: each point's sigma is sqrt(err^2 + floor^2), where err is the
saturated flux's autocorrelation-aware error and floor = 1e-3 max|Q| keeps
points without transport (Q = 0 exactly, error 0) from getting infinite
weight.  Confidence intervals are Wald intervals, parameter +- t_{0.975, dof}
times the standard error, from the covariance at the optimum; when the
reduced chi^2 exceeds 1 (the form does not fit within the error bars) the
covariance is scaled by it, as the Particle Data Group does for
inconsistent data, so a wrong form gets wider rather than falsely tight
intervals.  Near the threshold u_t and alpha are strongly correlated; their
correlation coefficient is reported.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

FORMS = ("power", "alpha2", "alpha3", "bagnold", "ho")
FORM_TEXT = {"power": "A (u* - u_t)^alpha", "alpha2": "A (u* - u_t)^2",
             "alpha3": "A (u* - u_t)^3", "bagnold": "A u*^3 (Bagnold 1941)",
             "ho": "A (u*^2 - u_t^2) (Ho et al. 2011)"}
PARAMETERS = {"power": ("A", "u_t", "alpha"), "alpha2": ("A", "u_t"), "alpha3": ("A", "u_t"),
              "bagnold": ("A",), "ho": ("A", "u_t")}
CONFIDENCE = 0.95
FLOOR_FRACTION = 1e-3


def flux_model(form: str, u: np.ndarray, *p: float) -> np.ndarray:
    u = np.asarray(u, float)
    if form == "power":
        A, ut, alpha = p
        return A * np.clip(u - ut, 0.0, None) ** alpha
    if form in ("alpha2", "alpha3"):
        A, ut = p
        return A * np.clip(u - ut, 0.0, None) ** (2 if form == "alpha2" else 3)
    if form == "bagnold":
        (A,) = p
        return A * u ** 3
    if form == "ho":
        A, ut = p
        return A * np.clip(u ** 2 - ut ** 2, 0.0, None)
    raise ValueError(f"form = {form!r} is not allowed: one of {', '.join(FORMS)}")


@dataclass(frozen=True)
class FluxLawFit:
    """A fitted form: parameter values, standard errors and confidence
    intervals (at ``CONFIDENCE``), chi^2 and its degrees of freedom, AIC."""
    form: str
    names: tuple[str, ...]
    values: tuple[float, ...]
    errors: tuple[float, ...]
    intervals: tuple[tuple[float, float], ...]
    covariance: np.ndarray
    chi2: float
    dof: int
    n_points: int
    ok: bool = True
    message: str = ""

    def __getitem__(self, name: str) -> float:
        return self.values[self.names.index(name)]

    def error(self, name: str) -> float:
        return self.errors[self.names.index(name)]

    def interval(self, name: str) -> tuple[float, float]:
        return self.intervals[self.names.index(name)]

    @property
    def reduced_chi2(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    @property
    def aic(self) -> float:
        return self.chi2 + 2 * len(self.names)

    def predict(self, u: np.ndarray) -> np.ndarray:
        return flux_model(self.form, u, *self.values)

    def correlation(self, a: str, b: str) -> float:
        i, j = self.names.index(a), self.names.index(b)
        c = self.covariance
        return float(c[i, j] / math.sqrt(c[i, i] * c[j, j])) if c[i, i] > 0 and c[j, j] > 0 \
            else math.nan

    def as_row(self) -> dict:
        row = {"form": self.form, "law": FORM_TEXT[self.form], "n_points": self.n_points,
               "chi2": self.chi2, "dof": self.dof, "reduced_chi2": self.reduced_chi2,
               "aic": self.aic, "ok": self.ok, "message": self.message}
        for name in ("A", "u_t", "alpha"):
            if name in self.names:
                lo, hi = self.interval(name)
                row.update({name: self[name], f"{name}_err": self.error(name),
                            f"{name}_lo": lo, f"{name}_hi": hi})
            else:
                fixed = {"alpha2": 2.0, "alpha3": 3.0, "bagnold": 3.0}.get(self.form)
                row.update({name: fixed if name == "alpha" else math.nan,
                            f"{name}_err": math.nan, f"{name}_lo": math.nan,
                            f"{name}_hi": math.nan})
        return row


def _sigma(q: np.ndarray, err: np.ndarray) -> np.ndarray:
    floor = FLOOR_FRACTION * max(float(np.max(np.abs(q))), 1e-12)
    err = np.where(np.isfinite(err), err, 0.0)
    return np.sqrt(err ** 2 + floor ** 2)


def _best_amplitude(shape: np.ndarray, q: np.ndarray, w: np.ndarray) -> float:
    """A minimising sum w (q - A shape)^2 (closed form)."""
    den = float(np.sum(w * shape ** 2))
    return float(np.sum(w * shape * q)) / den if den > 0 else 0.0


def _start(form: str, u: np.ndarray, q: np.ndarray, w: np.ndarray) -> list[float]:
    """A grid search over u_t (and alpha) with A solved exactly: a safe start."""
    if form == "bagnold":
        return [_best_amplitude(u ** 3, q, w)]
    moving = u[q > FLOOR_FRACTION * q.max()] if q.max() > 0 else u
    top = float(moving.min()) if len(moving) else float(u.min())
    uts = np.linspace(0.0, top * 0.999, 40)
    alphas = np.linspace(0.8, 5.0, 43) if form == "power" else [None]
    best, start = math.inf, None
    for ut in uts:
        for alpha in alphas:
            p_shape = (1.0, ut) if alpha is None else (1.0, ut, alpha)
            shape = flux_model(form, u, *p_shape)
            A = _best_amplitude(shape, q, w)
            chi2 = float(np.sum(w * (q - A * shape) ** 2))
            if chi2 < best:
                best, start = chi2, [A, ut] + ([] if alpha is None else [alpha])
    return start


def fit_flux_law(u_star, q_s, q_err, form: str = "power") -> FluxLawFit:
    """Fit `form` to the saturated fluxes q_s(u_star) +- q_err (see module notes)."""
    u = np.asarray(u_star, float)
    q = np.asarray(q_s, float)
    e = np.asarray(q_err, float)
    keep = np.isfinite(u) & np.isfinite(q)
    u, q, e = u[keep], q[keep], e[keep]
    names = PARAMETERS[form]
    k = len(names)
    nan = tuple(math.nan for _ in names)
    if len(u) < k + 1 or not np.any(q > 0):
        return FluxLawFit(form, names, nan, nan, tuple((math.nan, math.nan) for _ in names),
                          np.full((k, k), math.nan), math.nan, len(u) - k, len(u), ok=False,
                          message=f"{len(u)} points with {int(np.sum(q > 0))} moving: "
                                  f"too few for {k} parameters")
    sigma = _sigma(q, e)
    w = 1.0 / sigma ** 2
    p0 = _start(form, u, q, w)
    lower = [0.0] + ([0.0] if k > 1 else []) + ([0.3] if k > 2 else [])
    upper = [np.inf] + ([float(u.max())] if k > 1 else []) + ([8.0] if k > 2 else [])
    p0 = [min(max(v, lo + 1e-12), hi - 1e-12) if math.isfinite(hi) else max(v, lo + 1e-12)
          for v, lo, hi in zip(p0, lower, upper)]
    message = ""
    try:
        p, cov = optimize.curve_fit(lambda x, *pp: flux_model(form, x, *pp), u, q, p0=p0,
                                    sigma=sigma, absolute_sigma=True, bounds=(lower, upper),
                                    maxfev=20000)
        ok = bool(np.all(np.isfinite(cov)))
        if not ok:
            message = "covariance not finite: a parameter is not determined by the data"
    except (RuntimeError, ValueError) as exc:
        p, cov, ok, message = np.array(p0, float), np.full((k, k), math.nan), False, str(exc)
    resid = (q - flux_model(form, u, *p)) / sigma
    chi2 = float(np.sum(resid ** 2))
    dof = len(u) - k
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    cov = np.asarray(cov, float) * scale
    err = tuple(float(math.sqrt(c)) if c >= 0 else math.nan for c in np.diag(cov))
    tq = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof)) if dof > 0 else math.inf
    intervals = tuple((float(v - tq * s), float(v + tq * s)) for v, s in zip(p, err))
    return FluxLawFit(form, names, tuple(float(v) for v in p), err, intervals, cov, chi2, dof,
                      len(u), ok=ok, message=message)


def fit_all_forms(u_star, q_s, q_err) -> dict[str, FluxLawFit]:
    return {form: fit_flux_law(u_star, q_s, q_err, form) for form in FORMS}
