"""Saturation of a flux series Q(t): end of the transient, plateau value Q_s
with an autocorrelation-aware error bar, and a verdict on whether the run
has saturated.

Order of the computation (``detect_saturation``):

1. End of the transient t_sat: the start index i that maximises the number of
   effectively independent samples after it, n_eff(i) = (n - i) / g(i), with
   g(i) the statistical inefficiency of the remainder (Chodera, J. Chem.
   Theory Comput. 12, 1799, 2016).  A transient inflates both the variance and
   g of any remainder that still contains it, so cutting it off pays until the
   cut starts to cost more samples than it saves.  Candidate cuts lie on a
   grid of at most ``n_candidates`` points in the first ``max_cut`` of the run.
2. Q_s and its error: mean of the plateau and sqrt(s^2 g / n), g by Sokal's
   window (analysis.stats).
3. Verdict.  A run is *not saturated* when
   (a) a transient fitted over the whole run, Q(t) = Q_inf + B exp(-t/T),
       changes Q significantly (4 standard errors, g-corrected) and reaches
       the plateau's error bar only after the last allowed cut (step 1);
       otherwise the cut moves to where the fitted transient falls below
       that error bar, if that is later than Chodera's;
   (b) its plateau holds fewer than ``n_eff_min`` independent samples (the
       error bar itself is then unreliable); or
   (c) the plateau still drifts: the means of its two halves differ by more
       than ``drift_z`` times their combined error.
4. How much longer (``extra_time``): for (a), the run length at which the
   fitted transient ends within the allowed cut and leaves n_eff_min
   independent samples, the error bar shrinking as the run grows (a fixed
   point), plus 50 %; for (b), 1.5 times the time to reach n_eff_min
   samples at the measured correlation time, and at least half the run
   again, since g from a short plateau is biased low; for (c) alone, the run
   length again (marked ``extra_time_rough``).  At most 20 run lengths.
   Known limit: a series only ~10 correlation times long underestimates its
   correlation time and passes criterion (b) now and then (tests: about a
   third of 5-independent-sample series pass).

Times are in the units of t (t0 for the engines' series).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from .stats import correlated_mean, statistical_inefficiency


@dataclass(frozen=True)
class Saturation:
    """The saturation analysis of one series (see the module notes).

    t_sat: end of the transient; mean, error: Q_s and its one-sigma error;
    g: statistical inefficiency of the plateau in samples; tau_int: its
    integrated autocorrelation time in units of t; n_eff: independent samples
    in the plateau; saturated: the verdict; reasons: why not; extra_time: how
    much longer the run should have gone (0 when saturated); extra_time_rough:
    the extra time is a rule of thumb rather than a fit; drift: difference of
    the plateau's second-half and first-half means, drift_error its error.
    """
    t_sat: float
    index: int
    mean: float
    error: float
    g: float
    tau_int: float
    n_eff: float
    duration: float
    saturated: bool
    reasons: tuple[str, ...] = field(default_factory=tuple)
    extra_time: float = 0.0
    extra_time_rough: bool = False
    drift: float = 0.0
    drift_error: float = 0.0
    relaxation_time: float = math.nan

    @property
    def needed_duration(self) -> float:
        return self.duration + self.extra_time

    def as_row(self) -> dict:
        return {"t_sat": self.t_sat, "Q_s": self.mean, "Q_s_err": self.error,
                "g": self.g, "tau_int": self.tau_int, "n_eff": self.n_eff,
                "duration": self.duration, "saturated": self.saturated,
                "reasons": "; ".join(self.reasons), "extra_time": self.extra_time,
                "extra_time_rough": self.extra_time_rough, "drift": self.drift,
                "drift_err": self.drift_error, "relaxation_time": self.relaxation_time}


def transient_end(q: np.ndarray, n_candidates: int = 60, max_cut: float = 0.75) -> int:
    """Index that maximises n_eff of the remainder (step 1 of the module notes)."""
    q = np.asarray(q, float)
    n = len(q)
    if n < 8:
        return 0
    last = max(1, int(max_cut * n))
    candidates = np.unique(np.linspace(0, last, min(n_candidates, last + 1)).astype(int))
    best, best_neff = 0, -1.0
    for i in candidates:
        rest = q[i:]
        if len(rest) < 4:
            break
        if np.ptp(rest) == 0.0:  # a constant remainder: perfectly saturated
            return int(i)
        neff = len(rest) / statistical_inefficiency(rest)
        if neff > best_neff:
            best, best_neff = int(i), neff
    return best


@dataclass(frozen=True)
class Relaxation:
    """q(t) = asymptote + amplitude exp(-(t - t_start)/time), fitted by least
    squares over [t_start, t_start + span].  change = amplitude (1 -
    exp(-span/time)) is the fitted change over the run, change_error its
    standard error (delta method) with the residuals' correlation
    (statistical inefficiency g) taken into account: unlike the amplitude
    alone it stays well determined when time >> span and the transient looks
    like a straight line."""
    asymptote: float
    amplitude: float
    time: float
    change: float
    change_error: float
    residual_sd: float
    t_start: float

    @property
    def significant(self) -> bool:
        return abs(self.change) > RELAXATION_Z * self.change_error

    def end(self, tolerance: float) -> float:
        """When |amplitude| exp(-(t - t_start)/time) falls to tolerance."""
        if abs(self.amplitude) <= tolerance:
            return self.t_start
        return self.t_start + self.time * math.log(abs(self.amplitude) / tolerance)


#: the fewest independent samples a plateau needs (criterion (b)); a sweep may ask
#: another number ([continuation] min_samples), never below MIN_SAMPLES_FLOOR: a
#: plateau of n independent samples is 2 n correlation times long, and one of about
#: 10 or fewer underestimates its correlation time (the known limit above)
N_EFF_MIN = 20.0
MIN_SAMPLES_FLOOR = 10.0
MAX_EXTRA = 20.0  # extra times are capped at 20 run lengths (and marked rough)
RELAXATION_Z = 4.0  # a fitted transient counts when its change exceeds 4 standard errors


def relaxation_fit(t: np.ndarray, q: np.ndarray) -> Relaxation | None:
    """Fit an exponential relaxation to the whole series, or None if the fit fails."""
    from scipy.optimize import curve_fit

    t = np.asarray(t, float)
    q = np.asarray(q, float)
    tt = t - t[0]
    span = float(tt[-1]) if len(tt) else 0.0
    if span <= 0.0 or len(q) < 8:
        return None

    def model(x, a, b, T):
        return a + b * np.exp(-x / T)

    tail = q[-max(2, len(q) // 5):]
    head = q[: max(1, len(q) // 20)]
    dt = span / (len(q) - 1)
    best = None
    for T0 in (span / 20.0, span / 5.0, span, 5.0 * span):  # several starts: the fit is not convex
        p0 = (float(tail.mean()), float(head.mean() - tail.mean()), T0)
        try:
            p, cov = curve_fit(model, tt, q, p0=p0, bounds=([-np.inf, -np.inf, dt],
                                                             [np.inf, np.inf, span * 1e3]),
                               maxfev=5000)
        except (RuntimeError, ValueError):
            continue
        sse = float(np.sum((q - model(tt, *p)) ** 2))
        if best is None or sse < best[0]:
            best = (sse, p, cov)
    if best is None:
        return None
    _, p, cov = best
    a, b, T = (float(v) for v in p)
    resid = q - model(tt, a, b, T)
    if not (math.isfinite(T) and math.isfinite(b) and np.all(np.isfinite(cov))):
        return None
    g = statistical_inefficiency(resid)
    decay = math.exp(-span / T)
    change = b * (1.0 - decay)
    jac = np.array([1.0 - decay, -b * decay * span / T ** 2])
    change_err = math.sqrt(max(float(jac @ cov[1:, 1:] @ jac), 0.0) * g)
    return Relaxation(a, b, T, change, change_err, float(np.std(resid)), float(t[0]))


def _duration_for(fit: Relaxation, q: np.ndarray, t: np.ndarray, dt: float, duration: float,
                  n_eff_min: float, max_cut: float) -> float:
    """The run length D at which the fitted transient ends within max_cut D and
    leaves a plateau of n_eff_min independent samples, the transient's end
    being where it falls to the plateau's error bar sd sqrt(g dt / L_plateau),
    itself shrinking as D grows: iterated to a fixed point, plus 50 %."""
    tail = q[int(max_cut * len(q)):]
    g = correlated_mean(tail).g
    sd = fit.residual_sd
    D = duration
    for _ in range(50):
        plateau = D  # the longest plateau possible: the smallest tolerance, the latest end
        tolerance = sd * math.sqrt(g * dt / plateau)
        t_end = fit.end(tolerance) - t[0]
        D_new = max(t_end / max_cut, t_end + n_eff_min * g * dt, duration)
        if abs(D_new - D) < 1e-3 * D:
            break
        D = D_new
    return 1.5 * D_new  # the fitted time is uncertain: err on the long side


def detect_saturation(t: np.ndarray, q: np.ndarray, n_eff_min: float = N_EFF_MIN,
                      drift_z: float = 3.0, n_candidates: int = 60,
                      max_cut: float = 0.75, flux_tolerance: float = 1e-4) -> Saturation:
    """Saturation analysis of the series q(t), equally spaced in t; see the
    module notes for the order of the steps and the criteria.

    flux_tolerance: changes of q smaller than this are irrelevant (a transient
    or drift below it never makes a run unsaturated; a plateau whose whole
    range is below it counts as saturated).  The default 1e-4 mean-grain
    masses per t0 per d is about 1 % of the flux of a single grain moving at
    0.4 sqrt(g d) in a 40 d box: a bed whose last grains settle is at rest.
    """
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    if len(t) != len(q):
        raise ValueError(f"t and q differ in length ({len(t)} and {len(q)})")
    n = len(q)
    dt = float(np.median(np.diff(t))) if n > 1 else math.nan
    duration = float(t[-1] - t[0] + dt) if n > 1 else 0.0
    if n < 8:
        return Saturation(t_sat=float(t[0]) if n else math.nan, index=0,
                          mean=float(q.mean()) if n else math.nan, error=math.inf,
                          g=1.0, tau_int=math.nan, n_eff=float(n), duration=duration,
                          saturated=False, reasons=(f"only {n} samples",),
                          extra_time=max(duration, (8 - n) * (dt if n > 1 else 1.0)),
                          extra_time_rough=True)

    i = transient_end(q, n_candidates, max_cut)
    reasons = []
    extra, rough = 0.0, False
    fit = relaxation_fit(t, q)
    relax = math.nan
    last = int(max_cut * n)
    if fit is not None and fit.significant and np.ptp(q[i:]) > 0.0:
        relax = fit.time
        tolerance = max(correlated_mean(q[i:]).error, flux_tolerance)
        t_end = fit.end(tolerance)
        if t_end > t[i]:
            j = int(np.searchsorted(t, t_end))
            if j > last:
                reasons.append(f"transient still decaying: fitted relaxation time {fit.time:.3g}, "
                               f"within the error bar only at t = {t_end:.4g}")
                extra = _duration_for(fit, q, t, dt, duration, n_eff_min, max_cut) - duration
                extra = max(extra, 0.25 * duration)
                i = last
            else:
                i = j
    plateau = q[i:]
    est = correlated_mean(plateau)
    if np.ptp(plateau) <= flux_tolerance:  # a bed at rest: Q = 0 or nearly
        return Saturation(t_sat=float(t[i]), index=i, mean=est.mean,
                          error=est.error if np.ptp(plateau) > 0 else 0.0, g=est.g,
                          tau_int=0.5 * est.g * dt, n_eff=est.n_eff, duration=duration,
                          saturated=True)
    if est.n_eff < n_eff_min:
        reasons.append(f"plateau has {est.n_eff:.1f} independent samples "
                       f"(fewer than {n_eff_min:g})")
        # g from a short plateau is biased low, so the marginal time is too:
        # ask for 1.5 times it, and at least half the run again.
        extra = max(extra, 1.5 * (n_eff_min - est.n_eff) * est.g * dt, 0.5 * duration)
    half = len(plateau) // 2
    first, second = plateau[:half], plateau[half:]
    # Both halves share the plateau's correlation time; each half's own g
    # would be noisier.
    var = float(plateau.var(ddof=1))
    drift = float(second.mean() - first.mean())
    drift_err = math.sqrt(var * est.g / max(len(first), 1) + var * est.g / max(len(second), 1))
    if abs(drift) > drift_z * drift_err and abs(drift) > flux_tolerance:
        reasons.append(f"plateau drifts by {drift:.3g} +- {drift_err:.2g} between its halves")
        if extra == 0.0:  # no fitted transient to go by: a rule of thumb
            extra, rough = duration, True
    if extra > MAX_EXTRA * duration:  # an extrapolation that far means little
        extra, rough = MAX_EXTRA * duration, True
    saturated = not reasons
    return Saturation(t_sat=float(t[i]), index=i, mean=est.mean, error=est.error, g=est.g,
                      tau_int=0.5 * est.g * dt, n_eff=est.n_eff, duration=duration,
                      saturated=saturated, reasons=tuple(reasons),
                      extra_time=0.0 if saturated else float(extra), extra_time_rough=rough,
                      drift=drift, drift_error=drift_err, relaxation_time=relax)


def continuation_plan(runs: pd.DataFrame, max_duration: float,
                      keys=("engine", "profile", "u_star"),
                      round_to: float = 0.0) -> pd.DataFrame:
    """How much longer each run must be continued, from the saturation
    verdicts of a point's replicas (one row per run, a pandas DataFrame).

    runs: the columns ``keys`` (the point: its replicas share them), duration
    (the run's length so far, t0), saturated and extra_time (as in
    Saturation.as_row); optionally bed_exhausted (True: left as it is,
    since a longer run of an exhausted bed measures the same depth-limited
    flux).  max_duration: the cap on a run's total length, t0 (the sweep
    file's).  round_to: continue by whole multiples of it (e.g. the output
    interval; 0: not rounded).

    Rule: a saturated run is not continued.  The unsaturated replicas of a
    point are all continued to one target length, the longest that any of
    them asks for (duration + extra_time): they are the same physics on other
    beds, and a short series underestimates its own correlation and
    relaxation times, so the longest request is the best estimate for each.
    The target is capped at max_duration; a run already there stays as it is.

    Returns a copy of runs with the columns continue_by (t0), new_duration and
    continuation (text: 'saturated', 'continue', 'continue (capped at ...)',
    'at the cap: ...', 'bed exhausted: not continued', 'no verdict').
    """
    if not max_duration > 0:
        raise ValueError(f"max_duration = {max_duration} is not allowed: > 0")
    missing = [c for c in list(keys) + ["duration", "saturated", "extra_time"]
               if c not in runs.columns]
    if missing:
        raise ValueError(f"runs lack the columns {missing}")
    out = runs.copy()
    duration = out["duration"].to_numpy(float)
    saturated = out["saturated"].fillna(False).astype(bool).to_numpy()
    extra = out["extra_time"].to_numpy(float)
    exhausted = out["bed_exhausted"].fillna(False).astype(bool).to_numpy() \
        if "bed_exhausted" in out.columns else np.zeros(len(out), bool)
    wanted = ~saturated & ~exhausted & np.isfinite(extra)
    request = pd.Series(np.where(wanted, duration + np.where(wanted, extra, 0.0), np.nan),
                        index=out.index)
    target = request.groupby([out[k] for k in keys], dropna=False).transform("max").to_numpy()
    continue_by = np.zeros(len(out))
    status = np.full(len(out), "saturated", dtype=object)
    for i in range(len(out)):
        if exhausted[i]:
            status[i] = "bed exhausted: not continued"
        elif saturated[i]:
            continue
        elif not np.isfinite(extra[i]):
            status[i] = "no verdict"
        elif duration[i] >= max_duration:
            status[i] = (f"at the cap: left unsaturated (max_duration = {max_duration:g} t0 "
                         f"reached; {target[i] - duration[i]:.4g} t0 more asked for)")
        else:
            goal = min(target[i], max_duration)
            by = goal - duration[i]
            if round_to > 0:
                by = min(math.ceil(by / round_to - 1e-9) * round_to,
                         math.floor((max_duration - duration[i]) / round_to + 1e-9) * round_to)
            continue_by[i] = max(by, 0.0)
            status[i] = "continue" if target[i] <= max_duration else \
                f"continue (capped at max_duration = {max_duration:g} t0)"
    out["continue_by"] = continue_by
    out["new_duration"] = duration + continue_by
    out["continuation"] = status
    return out


def time_to_relative_error(t: np.ndarray, q: np.ndarray, target: float = 0.05,
                           t_sat: float | None = None) -> float:
    """The shortest run time T at which the plateau mean of Q over [t_sat, T]
    has a relative error (Sokal's g-corrected error, analysis.stats) at or
    below `target`, and stays there to the end; NaN when the run never gets
    there (or its plateau mean is 0).  t_sat: the end of the transient
    (``detect_saturation``'s when not given).  Meant for speed figures: one
    run's error bar, not the bed-to-bed scatter (analysis.replicas)."""
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    if t_sat is None:
        t_sat = detect_saturation(t, q).t_sat
    start = int(np.searchsorted(t, t_sat))
    found = math.nan
    # from the end backwards: the earliest T after which every longer window is good
    for k in range(len(t), start + 4, -1):
        est = correlated_mean(q[start:k])
        if est.mean == 0.0 or not est.error <= target * abs(est.mean):
            break
        found = float(t[k - 1])
    return found
