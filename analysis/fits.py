"""Flux laws Q_s(u*): weighted least-squares fits with profile-likelihood
confidence intervals, and their comparison with published forms.

Forms (u in sqrt(g d), Q in mean-grain masses per t0 per d):

- ``power``:     Q = A max(u - u_t, 0)^alpha      (free A, u_t, alpha)
- ``alpha2``:    Q = A max(u - u_t, 0)^2          (the original study, logarithmic profile)
- ``alpha3``:    Q = A max(u - u_t, 0)^3          (the original study, parabolic profile)
- ``bagnold``:   Q = A u^3                        (Bagnold 1941)
- ``ho``:        Q = A max(u^2 - u_t^2, 0)        (Ho et al., PRL 106, 094501, 2011)
- ``crossover``: Q = A x^2 (1 + x / u_c), x = max(u - u_t, 0): quadratic near
  the threshold, cubic beyond u - u_t ~ u_c (the original study's parabolic
  finding: "near the threshold velocity, saturated flux increases quadratically",
  Osanloo 2008, abstract).

Weights: each point's sigma is sqrt(err^2 + floor^2), where err is the
point's error (the replica error of analysis.replicas) and floor = 1e-3
max|Q| keeps points without transport (Q = 0 exactly, error 0) from getting
infinite weight.

Order of ``fit_flux_law``:

1. Every form is A times a shape; for given shape parameters theta (u_t,
   alpha, u_c) the best A >= 0 is closed-form, so chi^2 is minimised over
   theta only: a grid over the bounds (u_t in [0, max u], alpha in [0.3, 8],
   u_c in [1e-3, 1e3] max u, log-spaced), then a local refinement.
2. Standard errors and the u_t-alpha correlation from the curvature at the
   optimum (the covariance (J^T W J)^-1), scaled by the reduced chi^2 when it
   exceeds 1.  They are for reference: near the threshold u_t and alpha are
   correlated at -0.7 to -0.98 and chi^2 is far from quadratic, so an
   interval value +- t s misrepresents them.
3. Intervals: profile likelihood.  For each parameter p, chi^2_p(v) is the
   minimum of chi^2 over the other parameters with p = v; the interval is
   {v : chi^2_p(v) - chi^2_min <= Delta}.  Delta = 3.84 (chi^2 with 1
   degree of freedom at 95 %) when the errors are trusted, i.e. reduced
   chi^2 <= 1; otherwise the errors are judged too small and scaled by the
   reduced chi^2 s^2, as the Particle Data Group does for inconsistent data,
   and Delta = F_{1,dof}(95 %) s^2 (the likelihood-ratio analogue of a
   t interval, t^2 = F_{1,dof}).  An interval that runs into a bound of its
   parameter stops there and says so (``at_bound``).  The intervals'
   coverage is tested on synthetic data (tests/test_fits.py): nominal with
   trusted errors, 96-98 % with the scaling.  (On those laws a Wald interval
   value +- 1.96 s also covered 94.5-96 % of the time; what it gets wrong is
   the shape: symmetric where chi^2 is not, reaching u_t < 0 or alpha below
   its bound.)  The errors given should be the pooled ones of
   analysis.replicas.pool_bed_scatter: with each point's own 3-replica
   error as its weight the intervals cover only 90-92 %.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import optimize, stats

FORMS = ("power", "alpha2", "alpha3", "bagnold", "ho", "crossover")
FORM_TEXT = {"power": "A (u* - u_t)^alpha", "alpha2": "A (u* - u_t)^2",
             "alpha3": "A (u* - u_t)^3", "bagnold": "A u*^3 (Bagnold 1941)",
             "ho": "A (u*^2 - u_t^2) (Ho et al. 2011)",
             "crossover": "A x^2 (1 + x/u_c), x = u* - u_t (quadratic, then cubic)"}
PARAMETERS = {"power": ("A", "u_t", "alpha"), "alpha2": ("A", "u_t"), "alpha3": ("A", "u_t"),
              "bagnold": ("A",), "ho": ("A", "u_t"), "crossover": ("A", "u_t", "u_c")}
ROW_PARAMETERS = ("A", "u_t", "alpha", "u_c")
FIXED_ALPHA = {"alpha2": 2.0, "alpha3": 3.0, "bagnold": 3.0}
ORIGINAL_STUDY_ALPHA = {"log": 2.0, "parabolic": 3.0}  # Osanloo 2008 (MODEL.md)
CONFIDENCE = 0.95
FLOOR_FRACTION = 1e-3
ALPHA_BOUNDS = (0.3, 8.0)
U_C_BOUNDS = (1e-3, 1e3)  # times max u*


def shape(form: str, u, theta) -> np.ndarray:
    """Q / A for shape parameters theta (u_t, alpha or u_c), broadcasting:
    theta's entries may be arrays of shape (m, 1) against u of shape (n,)."""
    u = np.asarray(u, float)
    if form == "bagnold":
        return u ** 3
    ut = theta[0]
    x = np.clip(u - ut, 0.0, None)
    if form == "power":
        return x ** theta[1]
    if form == "alpha2":
        return x ** 2
    if form == "alpha3":
        return x ** 3
    if form == "ho":
        return np.clip(u ** 2 - ut ** 2, 0.0, None)
    if form == "crossover":
        return x ** 2 * (1.0 + x / theta[1])
    raise ValueError(f"form = {form!r} is not allowed: one of {', '.join(FORMS)}")


def flux_model(form: str, u: np.ndarray, *p: float) -> np.ndarray:
    """Q(u) of a form with parameters p = (A, *theta) in PARAMETERS order."""
    if form not in PARAMETERS:
        raise ValueError(f"form = {form!r} is not allowed: one of {', '.join(FORMS)}")
    return p[0] * shape(form, u, p[1:])


@dataclass(frozen=True)
class FluxLawFit:
    """A fitted form: parameter values, standard errors (curvature, for
    reference), profile-likelihood intervals at ``CONFIDENCE`` (with which
    ends stopped at a parameter bound), chi^2 and its degrees of freedom,
    AIC, and the chi^2 threshold Delta the intervals used.  u, q, sigma: the
    data fitted (for profiles and bands)."""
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
    at_bound: tuple[tuple[bool, bool], ...] = ()
    delta_chi2: float = math.nan
    interval_method: str = "profile likelihood"
    u: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False, compare=False)
    q: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False, compare=False)
    sigma: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False, compare=False)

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

    def profile(self, name: str, values) -> np.ndarray:
        """chi^2 minimised over the other parameters at each of ``values`` of
        ``name`` (minus nothing: compare with self.chi2 + self.delta_chi2)."""
        data = _Data(self.form, self.u, self.q, 1.0 / self.sigma ** 2)
        k = self.names.index(name)
        return np.array([data.profile(k, float(v)) for v in np.atleast_1d(values)])

    def as_row(self) -> dict:
        row = {"form": self.form, "law": FORM_TEXT[self.form], "n_points": self.n_points,
               "chi2": self.chi2, "dof": self.dof, "reduced_chi2": self.reduced_chi2,
               "aic": self.aic, "ok": self.ok, "message": self.message,
               "interval_method": self.interval_method}
        for name in ROW_PARAMETERS:
            if name in self.names:
                lo, hi = self.interval(name)
                k = self.names.index(name)
                at = self.at_bound[k] if self.at_bound else (False, False)
                row.update({name: self[name], f"{name}_err": self.error(name),
                            f"{name}_lo": lo, f"{name}_hi": hi, f"{name}_lo_at_bound": at[0],
                            f"{name}_hi_at_bound": at[1]})
            else:
                fixed = FIXED_ALPHA.get(self.form) if name == "alpha" else None
                row.update({name: math.nan if fixed is None else fixed, f"{name}_err": math.nan,
                            f"{name}_lo": math.nan, f"{name}_hi": math.nan,
                            f"{name}_lo_at_bound": False, f"{name}_hi_at_bound": False})
        if "u_t" in self.names and "alpha" in self.names:
            row["u_t_alpha_correlation"] = self.correlation("u_t", "alpha")
        return row


def point_sigma(q: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Each point's sigma: its error with the floor (module notes)."""
    floor = FLOOR_FRACTION * max(float(np.max(np.abs(q))), 1e-12)
    err = np.where(np.isfinite(err), err, 0.0)
    return np.sqrt(err ** 2 + floor ** 2)


class _Data:
    """The data of one fit and chi^2 over the parameters (A, *theta), with A
    solved in closed form where it is free."""

    def __init__(self, form: str, u: np.ndarray, q: np.ndarray, w: np.ndarray):
        self.form, self.u, self.q, self.w = form, u, q, w
        self.names = PARAMETERS[form]
        umax = float(u.max())
        bounds = [(0.0, math.inf)]
        if form in ("power", "alpha2", "alpha3", "ho", "crossover"):
            bounds.append((0.0, umax))
        if form == "power":
            bounds.append(ALPHA_BOUNDS)
        if form == "crossover":
            bounds.append((U_C_BOUNDS[0] * umax, U_C_BOUNDS[1] * umax))
        self.bounds = bounds
        self.log_scale = [False, False, form == "crossover"]  # u_c spans decades
        self._quadratic = None  # (grids, sum w S q, sum w S^2) on a theta grid, for A's profile

    def grid(self, k: int, n: int = 61) -> np.ndarray:
        lo, hi = self.bounds[k]
        if self.log_scale[k]:
            return np.geomspace(lo, hi, n)
        if k == 1:  # u_t: a regular grid plus the data's u*, where chi^2 has its kinks
            return np.unique(np.concatenate([np.linspace(lo, hi, n), self.u[self.u <= hi]]))
        return np.linspace(lo, hi, n)

    def chi2(self, A, theta) -> tuple[np.ndarray, np.ndarray]:
        """chi^2 for theta (entries of shape (m, 1) or scalars); A None: the
        best A >= 0 for each theta.  Returns (chi^2, A)."""
        S = shape(self.form, self.u, theta)
        S = np.atleast_2d(S)
        if A is None:
            sww = np.sum(self.w * S * S, axis=-1)
            swq = np.sum(self.w * S * self.q, axis=-1)
            A = np.where(sww > 0, swq / np.where(sww > 0, sww, 1.0), 0.0)
            A = np.clip(A, 0.0, None)
        A = np.asarray(A, float)
        r = self.q - A[..., None] * S if A.ndim else self.q - A * S
        return np.sum(self.w * r * r, axis=-1), A

    def minimise(self, fixed: dict[int, float]) -> tuple[float, np.ndarray]:
        """min chi^2 over the parameters not in ``fixed`` (index -> value);
        returns (chi^2, full parameter vector)."""
        k_all = len(self.names)
        free = [k for k in range(1, k_all) if k not in fixed]
        A = fixed.get(0)

        def full(theta_free):
            theta = []
            it = iter(theta_free)
            for k in range(1, k_all):
                theta.append(fixed[k] if k in fixed else next(it))
            return theta

        if not free:
            c, a = self.chi2(A, [np.array([[v]]) for v in full([])])
            return float(c[0]), np.array([float(a if np.ndim(a) == 0 else a[0]), *full([])])
        grids = [self.grid(k) for k in free]
        mesh = np.meshgrid(*grids, indexing="ij")
        flat = [m.reshape(-1, 1) for m in mesh]
        c, _ = self.chi2(A, full(flat))
        best = int(np.argmin(c))
        idx = np.unravel_index(best, mesh[0].shape)
        start = [g[i] for g, i in zip(grids, idx)]
        lows, highs = [], []
        for g, i in zip(grids, idx):
            lows.append(g[max(i - 1, 0)])
            highs.append(g[min(i + 1, len(g) - 1)])

        def objective(x):
            cc, _ = self.chi2(A, [np.array([[v]]) for v in full(np.atleast_1d(x))])
            return float(cc[0])

        if len(free) == 1:
            if highs[0] > lows[0]:
                res = optimize.minimize_scalar(objective, bounds=(lows[0], highs[0]),
                                               method="bounded",
                                               options={"xatol": 1e-9 * max(1.0, abs(highs[0]))})
                x = [float(res.x)] if res.fun <= float(c[best]) else start
            else:
                x = start
        else:
            bounds = [self.bounds[k] for k in free]
            res = optimize.minimize(objective, start, method="Nelder-Mead", bounds=bounds,
                                    options={"xatol": 1e-7, "fatol": 1e-6, "maxiter": 2000,
                                             "initial_simplex": _simplex(start, lows, highs)})
            x = list(res.x) if res.fun <= float(c[best]) else start
        theta = [np.array([[v]]) for v in full(x)]
        cc, a = self.chi2(A, theta)
        a = float(a if np.ndim(a) == 0 else a[0])
        return float(cc[0]), np.array([a, *[float(t[0, 0]) for t in theta]])

    def profile(self, k: int, value: float) -> float:
        """min chi^2 with parameter k held at value (see _profile_amplitude and
        _profile_shape for the three-parameter forms)."""
        if len(self.names) <= 2:  # nothing or one shape parameter left free: exact
            return self.minimise({k: value})[0]
        if k != 0:
            return self._profile_shape(k, value)
        return self._profile_amplitude(value)

    def _profile_amplitude(self, value: float) -> float:
        """min over both shape parameters of chi^2 at A = value.  chi^2 is a
        quadratic in A at each theta, sum w q^2 - 2 A sum w S q + A^2 sum w S^2,
        so on a fixed 201 x 201 theta grid the minimum is a few array
        operations; it is then refined three times on 21 x 21 grids spanning
        two cells either side of the best point (checked against a Nelder-Mead
        minimisation at the interval ends of 60 fits: agreement to 5e-3 in
        chi^2, against a threshold of 3.84; the first grid alone was off by up
        to 0.6)."""
        if self._quadratic is None:
            grids = [self.grid(j, 201) for j in (1, 2)]
            mesh = [m.reshape(-1, 1) for m in np.meshgrid(*grids, indexing="ij")]
            S = shape(self.form, self.u, mesh)
            self._quadratic = (grids, np.sum(self.w * S * self.q, axis=-1),
                               np.sum(self.w * S * S, axis=-1))
        grids, swq, sww = self._quadratic
        c = np.sum(self.w * self.q ** 2) - 2 * value * swq + value ** 2 * sww
        i = int(np.argmin(c))
        best = float(c[i])
        idx = np.unravel_index(i, (len(grids[0]), len(grids[1])))
        for _ in range(3):
            local = []
            for j, (g, ii) in enumerate(zip(grids, idx)):
                lo, hi = g[max(ii - 2, 0)], g[min(ii + 2, len(g) - 1)]
                local.append(np.geomspace(lo, hi, 21) if self.log_scale[j + 1]
                             else np.linspace(lo, hi, 21))
            mesh = [m.reshape(-1, 1) for m in np.meshgrid(*local, indexing="ij")]
            c, _ = self.chi2(value, mesh)
            i = int(np.argmin(c))
            best = min(best, float(c[i]))
            grids, idx = local, np.unravel_index(i, (21, 21))
        return best

    def _profile_shape(self, k: int, value: float) -> float:
        """min chi^2 with shape parameter k at value, A solved and the other
        shape parameter on a fine grid (401 points, and the data's u* for
        u_t), the minimum refined by a parabola through its grid neighbours
        (error far below the threshold 3.84; one array operation instead of an
        iterative minimisation, which the interval search calls ~60 times)."""
        j = 2 if k == 1 else 1
        g = self.grid(j, 401)
        theta = [None, None]
        theta[k - 1] = value
        theta[j - 1] = g.reshape(-1, 1)
        c, _ = self.chi2(None, theta)
        i = int(np.argmin(c))
        best = float(c[i])
        if not 0 < i < len(g) - 1:
            return best

        def at(x):
            theta[j - 1] = np.array([[x]])
            return float(self.chi2(None, theta)[0][0])

        x0, x1, x2 = g[i - 1], g[i], g[i + 1]
        y0, y1, y2 = c[i - 1], c[i], c[i + 1]
        den = (x0 - x1) * (x0 - x2) * (x1 - x2)
        a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
        if a > 0:  # a convex neighbourhood: the parabola's minimum
            b = (x2 ** 2 * (y0 - y1) + x1 ** 2 * (y2 - y0) + x0 ** 2 * (y1 - y2)) / den
            xm = min(max(-b / (2 * a), x0), x2)
            predicted = a * xm ** 2 + b * xm + (y1 - a * x1 ** 2 - b * x1)
            actual = at(xm)
            if actual <= best and abs(actual - predicted) < 1e-3:
                return actual
        # chi^2 not quadratic on the grid's scale (very precise data): Brent in the cell
        res = optimize.minimize_scalar(at, bounds=(x0, x2), method="bounded",
                                       options={"xatol": 1e-10 * max(1.0, abs(x2))})
        return min(best, float(res.fun))


def _simplex(start, lows, highs) -> np.ndarray:
    """A Nelder-Mead start simplex spanning one grid cell in each direction."""
    start = np.asarray(start, float)
    pts = [start]
    for j in range(len(start)):
        p = start.copy()
        step = 0.5 * (highs[j] - lows[j]) or 1e-3 * max(abs(start[j]), 1.0)
        p[j] = start[j] + step if start[j] + step <= highs[j] else start[j] - step
        pts.append(p)
    return np.array(pts)


def _covariance(data: _Data, p: np.ndarray) -> np.ndarray:
    """(J^T W J)^-1 at p, J by central differences (one-sided at a bound)."""
    k = len(p)
    J = np.zeros((len(data.u), k))
    for j in range(k):
        lo, hi = data.bounds[j]
        h = 1e-6 * max(abs(p[j]), 1e-3)
        up, down = p.copy(), p.copy()
        up[j] = min(p[j] + h, hi)
        down[j] = max(p[j] - h, lo)
        if up[j] == down[j]:
            return np.full((k, k), math.nan)
        J[:, j] = (flux_model(data.form, data.u, *up) - flux_model(data.form, data.u, *down)) \
            / (up[j] - down[j])
    M = J.T @ (data.w[:, None] * J)
    try:
        cov = np.linalg.inv(M)
    except np.linalg.LinAlgError:
        return np.full((k, k), math.nan)
    if not np.all(np.isfinite(cov)) or np.any(np.diag(cov) < 0):
        return np.full((k, k), math.nan)
    return cov


def _endpoint(data: _Data, k: int, p_hat: float, chi2_min: float, delta: float,
              step: float, direction: int) -> tuple[float, bool]:
    """Where chi^2_k(v) - chi^2_min reaches delta going from p_hat in
    ``direction``; (the bound, True) if it never does before the bound."""
    lo, hi = data.bounds[k]
    bound = hi if direction > 0 else lo

    def excess(v):
        return data.profile(k, v) - chi2_min - delta

    def excess_known(v):  # at p_hat the profile is chi^2_min: excess -delta
        return -delta if v == p_hat else excess(v)

    inside = p_hat
    for _ in range(60):
        v = inside + direction * step
        if (direction > 0 and v >= bound) or (direction < 0 and v <= bound):
            if not math.isfinite(bound):
                return bound, True
            if excess(bound) <= 0:
                return bound, True
            v = bound
        if excess(v) > 0:
            return float(optimize.brentq(excess_known, min(inside, v), max(inside, v),
                                         xtol=1e-5 * max(abs(p_hat), step, 1e-9))), False
        inside = v
        step *= 2.0
    return bound, True


def _delta_chi2(chi2_min: float, dof: int, confidence: float, scale: bool) -> float:
    """The profile threshold (module notes, step 3)."""
    if scale and dof > 0 and chi2_min / dof > 1.0:
        return float(stats.f.ppf(confidence, 1, dof)) * chi2_min / dof
    return float(stats.chi2.ppf(confidence, 1))


def fit_flux_law(u_star, q_s, q_err, form: str = "power", confidence: float = CONFIDENCE,
                 scale_errors: bool = True) -> FluxLawFit:
    """Fit `form` to the saturated fluxes q_s(u_star) +- q_err (module notes).
    scale_errors: scale the errors by the reduced chi^2 when it exceeds 1
    (default); False trusts them as given (the errors and the intervals then
    assume q_err is exact)."""
    if form not in PARAMETERS:
        raise ValueError(f"form = {form!r} is not allowed: one of {', '.join(FORMS)}")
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
                                  f"too few for {k} parameters",
                          at_bound=tuple((False, False) for _ in names))
    sigma = point_sigma(q, e)
    data = _Data(form, u, q, 1.0 / sigma ** 2)
    chi2_min, p = data.minimise({})
    dof = len(u) - k
    scale = max(1.0, chi2_min / dof) if dof > 0 and scale_errors else 1.0
    cov = _covariance(data, p) * scale
    err = tuple(float(math.sqrt(c)) if c >= 0 else math.nan for c in np.diag(cov))
    message = "" if np.all(np.isfinite(cov)) else \
        "curvature singular: a parameter is not determined by the data (errors NaN)"
    delta = _delta_chi2(chi2_min, dof, confidence, scale_errors)
    first = math.sqrt(delta / scale)  # the first try: where a Wald interval would end
    intervals, at_bound = [], []
    for j in range(k):
        lo_b, hi_b = data.bounds[j]
        step = err[j] if math.isfinite(err[j]) and err[j] > 0 else \
            0.05 * ((hi_b - lo_b) if math.isfinite(hi_b) else max(abs(p[j]), 1.0))
        step = min(step, 0.25 * (hi_b - lo_b)) if math.isfinite(hi_b) else step
        step = max(step, 1e-6 * max(abs(p[j]), 1e-3))
        lo, lo_at = _endpoint(data, j, p[j], chi2_min, delta, first * step, -1)
        hi, hi_at = _endpoint(data, j, p[j], chi2_min, delta, first * step, +1)
        intervals.append((lo, hi))
        at_bound.append((lo_at, hi_at))
    if any(a or b for a, b in at_bound[1:]):
        ends = [f"{names[j]} {'lower' if a else ''}{' and ' if a and b else ''}"
                f"{'upper' if b else ''}" for j, (a, b) in enumerate(at_bound) if j and (a or b)]
        message = "; ".join(filter(None, [message, "interval reaches the bound of "
                                          + ", ".join(ends)]))
    return FluxLawFit(form, names, tuple(float(v) for v in p), err, tuple(intervals), cov,
                      chi2_min, dof, len(u), ok=True, message=message,
                      at_bound=tuple(at_bound), delta_chi2=delta, u=u, q=q, sigma=sigma)


def fit_all_forms(u_star, q_s, q_err, forms=FORMS) -> dict[str, FluxLawFit]:
    return {form: fit_flux_law(u_star, q_s, q_err, form) for form in forms}


def fit_points(points: pd.DataFrame, forms=FORMS, value: str = "Q_s",
               error: str | None = None) -> dict[str, FluxLawFit]:
    """All forms fitted to one flux law's points (a frame of
    analysis.replicas.replica_points, after pool_bed_scatter, for one engine
    and profile): the rows whose ``excluded`` is empty, or all rows if there
    is no such column.  error: the error column; by default
    ``{value}_err_fit`` (pooled bed scatter) if present, else ``{value}_err``."""
    use = points
    if "excluded" in points.columns:
        use = points[points["excluded"].fillna("").astype(str) == ""]
    if error is None:
        error = f"{value}_err_fit" if f"{value}_err_fit" in points.columns else f"{value}_err"
    return fit_all_forms(use["u_star"], use[value], use[error], forms)


def _nested_test(restricted: FluxLawFit, free: FluxLawFit,
                 constraints: int) -> tuple[float, float]:
    """Likelihood-ratio test of a form nested in the free power law: (delta chi^2,
    p-value), chi^2 with ``constraints`` degrees of freedom, or F when the free
    fit's reduced chi^2 exceeds 1 (the errors scaled as for the intervals)."""
    d = max(restricted.chi2 - free.chi2, 0.0)
    if free.dof > 0 and free.reduced_chi2 > 1.0:
        return d, float(stats.f.sf(d / constraints / free.reduced_chi2, constraints, free.dof))
    return d, float(stats.chi2.sf(d, constraints))


def compare_with_references(fits: dict[str, FluxLawFit], fluid_profile: str,
                            confidence: float = CONFIDENCE) -> pd.DataFrame:
    """The comparisons the report needs, one row each, for one flux law:

    - 'original study': the free exponent against alpha = 2 (log) or 3
      (parabolic): alpha with its profile interval, whether the study's value
      lies in it, and the likelihood-ratio test of the fixed-exponent form
      (nested: 1 constraint) -- the two agree, as the interval is the set of
      alphas that test does not reject;
    - 'quadratic near threshold' (parabolic only): the crossover form's u_c
      with its interval; ``consistent`` is True when the data resolve a
      quadratic range (the interval of u_c stops short of its lower bound,
      i.e. the pure cubic limit u_c -> 0 is rejected) and None when they do
      not (too few or too noisy points near the threshold: neither shown nor
      excluded); exponent_lo and exponent_hi: the local exponent
      d ln Q / d ln(u* - u_t) = 2 + x / (u_c + x) at the lowest and highest
      u* above the threshold; the note gives its AIC against alpha = 3;
    - 'Bagnold 1941': A u*^3, nested in the power law (u_t = 0, alpha = 3: 2
      constraints), likelihood-ratio test;
    - 'Ho et al. 2011': A (u*^2 - u_t^2), not nested: delta AIC only.

    Columns: reference, form, law, exponent, exponent_lo, exponent_hi, in_interval,
    delta_chi2, constraints, p_value, consistent (p >= 1 - confidence, or delta
    AIC <= 2 where not nested), delta_aic (against the best form of ``fits``),
    note.  Rows whose fits failed say so in ``note``.
    """
    fits = {f: fit for f, fit in fits.items() if fit is not None}
    ok = {f: fit for f, fit in fits.items() if fit.ok}
    best_aic = min((fit.aic for fit in ok.values()), default=math.nan)
    free = ok.get("power")
    rows = []

    def row(reference, form, **extra):
        fit = fits.get(form)
        r = {"reference": reference, "form": form, "law": FORM_TEXT[form],
             "exponent": math.nan, "exponent_lo": math.nan, "exponent_hi": math.nan,
             "in_interval": None, "delta_chi2": math.nan, "constraints": 0,
             "p_value": math.nan, "consistent": None,
             "delta_aic": fit.aic - best_aic if fit is not None and fit.ok else math.nan,
             "note": "" if fit is not None and fit.ok else
             f"{form} fit failed: {fit.message if fit is not None else 'not fitted'}"}
        r.update(extra)
        rows.append(r)

    alpha_ref = ORIGINAL_STUDY_ALPHA.get(fluid_profile)
    if alpha_ref is not None:
        form = "alpha2" if alpha_ref == 2.0 else "alpha3"
        extra = {"exponent": alpha_ref}
        if free is not None and form in ok:
            lo, hi = free.interval("alpha")
            d, pv = _nested_test(ok[form], free, 1)
            extra.update(exponent_lo=lo, exponent_hi=hi, in_interval=bool(lo <= alpha_ref <= hi),
                         delta_chi2=d, constraints=1, p_value=pv,
                         consistent=bool(pv >= 1 - confidence),
                         note=f"free alpha = {free['alpha']:.3g} [{lo:.3g}, {hi:.3g}]")
        elif free is None and form in ok:
            power = fits.get("power")
            extra["note"] = "no free exponent to compare: power fit " + \
                (f"failed: {power.message}" if power is not None else "not fitted")
        row(f"original study (alpha = {alpha_ref:g})", form, **extra)
    if fluid_profile == "parabolic" and "crossover" in fits:
        extra = {}
        cross = ok.get("crossover")
        if cross is not None:
            uc = cross["u_c"]
            lo, hi = cross.interval("u_c")
            above = cross.u[(cross.q > 0) & (cross.u > cross["u_t"])]
            xs = above - cross["u_t"]
            local = 2.0 + xs / (uc + xs) if len(xs) else np.array([math.nan])
            resolved = not cross.at_bound[2][0]  # the cubic limit u_c -> 0 is rejected
            note = (f"u_c = {uc:.3g} [{lo:.3g}, {hi:.3g}]: "
                    + ("a quadratic range is resolved" if resolved else
                       "no quadratic range resolved (the cubic limit u_c -> 0 is not rejected)")
                    + (f"; local exponent d ln Q / d ln(u* - u_t) {local.min():.3g} at u* = "
                       f"{above.min():.3g}, {local.max():.3g} at u* = {above.max():.3g}"
                       if len(xs) else ""))
            if "alpha3" in ok:
                note += f"; AIC {cross.aic - ok['alpha3'].aic:+.3g} against alpha = 3"
            extra = {"exponent": float(local.min()), "exponent_lo": float(local.min()),
                     "exponent_hi": float(local.max()),
                     "consistent": True if resolved else None, "note": note}
        row("original study (quadratic near threshold)", "crossover", **extra)
    if "bagnold" in fits:
        extra = {"exponent": 3.0}
        if free is not None and "bagnold" in ok:
            d, pv = _nested_test(ok["bagnold"], free, 2)
            extra.update(delta_chi2=d, constraints=2, p_value=pv,
                         consistent=bool(pv >= 1 - confidence))
        row("Bagnold 1941", "bagnold", **extra)
    if "ho" in fits:
        extra = {"exponent": math.nan}
        if "ho" in ok:
            extra["consistent"] = bool(ok["ho"].aic - best_aic <= 2.0)
        row("Ho et al. 2011", "ho", **extra)
    columns = ["reference", "form", "law", "exponent", "exponent_lo", "exponent_hi",
               "in_interval", "delta_chi2", "constraints", "p_value", "consistent",
               "delta_aic", "note"]
    return pd.DataFrame(rows, columns=columns)
