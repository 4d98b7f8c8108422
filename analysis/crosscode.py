"""Why the engines differ: the estimators of the cross-code verdict (the
report section of pycoupling.report.crosscode_report).  Pure functions of
tables; nothing here knows about engines or run folders.

Measured, per profile at one u*, on the same n beds (bed.seed) in both engines:

    Q_own,i     edmd with the scene's collision rule (Walton: r, mu, beta0)
    Q_m,i       edmd with the rule fitted to LIGGGHTS' binary impacts (edmd.match)
    Q_L,i(t)    LIGGGHTS with binary contacts of duration t; t_s the scene's
    Q_L,i(0)    bed i's hard limit: Q_L,i(t) extrapolated to t -> 0 (analysis.hard_limit)

The three forms of the ratio edmd / LIGGGHTS:

    as the scene sets them      R_scene = Q_own / Q_L(t_s)
    with matched collisions     R_match = Q_m / Q_L(t_s)
    against the hard limit      R_hard  = Q_m / Q_L(0)

and the factors whose product R_scene is, bed by bed exactly,
R_scene = F_rule * F_soft * R_hard:

    collision rule   F_rule = Q_own / Q_m        (edmd alone: Walton's beta0 = 0.35
                                                  against the rule LIGGGHTS' spring gives)
    softness         F_soft = Q_L(0) / Q_L(t_s)  (LIGGGHTS alone)
    left over        R_hard

An edmd variant V (other settings on top of the matched rule, e.g. without
sleeping grains) adds F_V = Q_V / Q_m and Q_V / Q_L(0).

Paired estimator.  Every quantity is formed bed by bed, with its runs' own
errors (independent runs, first-order propagation; F_soft shares its
measurements with the fit, so its error uses the limit's linear weights,
analysis.hard_limit.limit_weights), and the n per-bed values are combined by
analysis.replicas.combine_replicas: their plain mean, with an error from their
scatter between beds (never below the runs' own errors).  A ratio per bed
cancels what a bed does to both engines alike (its thickness, its surface:
in the validation replicas the same seeds came out high or low in every
variant), and the scatter of the per-bed ratios measures the rest, bed-to-bed
differences that act on one engine only included.  The ratio of the two means
over beds (their errors in quadrature; the error of a mean over beds includes
the scatter of the fluxes themselves) is given beside it.

Verdict.  A value's 95 % interval is Student's, with n - 1 degrees of freedom
(analysis.replicas.ReplicaMean.interval).  A factor whose interval excludes 1
is a *measured* cause; otherwise it is *not resolved*, and |F - 1| is at most
the interval's far end.  R_hard is what the measured causes leave: when its
interval excludes 1 the difference is *unexplained* here; otherwise none is
left at this precision.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .hard_limit import HardLimit, extrapolate_hard_limit, limit_weights
from .replicas import CONFIDENCE, ReplicaMean, combine_replicas, replica_points

OWN, MATCHED = "own", "matched"


def ratio(a: float, a_err: float, b: float, b_err: float) -> tuple[float, float]:
    """a / b with the first-order error of independent a and b; NaN when
    either is not positive (no transport: the ratio is undefined)."""
    if not (a > 0 and b > 0):
        return math.nan, math.nan
    r = a / b
    return r, r * math.hypot(a_err / a, b_err / b)


def softness_factor(t_contact, q_s, q_s_err, t_scene: float,
                    limit: HardLimit) -> tuple[float, float]:
    """F_soft = Q(0) / Q(t_scene) for one bed: Q(0) the limit fitted to
    (t_contact, q_s, q_s_err), Q(t_scene) the measured point at t_scene.
    Both are linear in the measurements (Q(0) = sum a_k Q_k), so
    dF/dQ_k = a_k / Q_s - [k = s] Q(0) / Q_s^2 and var F = sum (dF/dQ_k)^2
    err_k^2, times Birge's chi^2 / dof when the fit's form was rejected
    (limit.scaled), as for the limit's own error."""
    t = np.asarray(t_contact, float)
    q = np.asarray(q_s, float)
    err = np.asarray(q_s_err, float)
    at = np.flatnonzero(np.isclose(t, t_scene, rtol=1e-12, atol=0.0))
    if len(at) != 1:
        raise ValueError(f"t_scene = {t_scene!r} is not one of the fitted t_contact {t.tolist()}")
    s = int(at[0])
    if not (q[s] > 0 and limit.value > 0):
        return math.nan, math.nan
    a = limit_weights(t, err, limit.degree)
    grad = a / q[s]
    grad[s] -= limit.value / q[s] ** 2
    var = float(np.sum((grad * err) ** 2))
    if limit.scaled:
        var *= limit.chi2 / limit.dof
    return limit.value / q[s], math.sqrt(var)


def bed_limits(liggghts: pd.DataFrame, t_scene: float, degree="auto") -> pd.DataFrame:
    """Each bed's hard limit and softness factor.  liggghts: one row per run,
    columns seed, t_contact, Q_s, Q_s_err.  A bed with fewer than three
    finished durations (or a non-positive error) gets NaN and a note."""
    rows = []
    for seed, g in liggghts.groupby("seed", sort=True):
        g = g[np.isfinite(g["Q_s"]) & np.isfinite(g["Q_s_err"])].sort_values("t_contact")
        row = {"seed": seed, "n_t_contact": len(g), "Q_hard": math.nan, "Q_hard_err": math.nan,
               "F_soft": math.nan, "F_soft_err": math.nan, "degree": math.nan,
               "chi2": math.nan, "p_value": math.nan, "note": ""}
        scene_point = g[np.isclose(g["t_contact"], t_scene, rtol=1e-12, atol=0.0)]
        row["Q_scene"] = float(scene_point["Q_s"].iloc[0]) if len(scene_point) else math.nan
        row["Q_scene_err"] = float(scene_point["Q_s_err"].iloc[0]) if len(scene_point) else math.nan
        try:
            limit = extrapolate_hard_limit(g["t_contact"], g["Q_s"], g["Q_s_err"], degree)
        except ValueError as exc:
            row["note"] = str(exc)
            rows.append(row)
            continue
        row.update(Q_hard=limit.value, Q_hard_err=limit.error, degree=limit.degree,
                   chi2=limit.chi2, p_value=limit.p_value)
        if len(scene_point):
            row["F_soft"], row["F_soft_err"] = softness_factor(
                g["t_contact"], g["Q_s"], g["Q_s_err"], t_scene, limit)
        else:
            row["note"] = f"no finished run at the scene's t_contact = {t_scene:g}"
        rows.append(row)
    return pd.DataFrame(rows)


def mean_limit(liggghts: pd.DataFrame, degree="auto") -> tuple[pd.DataFrame, HardLimit | None]:
    """The other route, for comparison and the chart: Q_L(t) averaged over beds
    at each t (analysis.replicas.replica_points: errors with the bed-to-bed
    scatter), then extrapolated.  Returns (points per t_contact, limit or None
    when fewer than three durations have a finite mean and error)."""
    points = replica_points(liggghts.assign(engine="liggghts"), keys=("t_contact",),
                            min_replicas=1)
    ok = points[np.isfinite(points["Q_s"]) & np.isfinite(points["Q_s_err"])
                & (points["Q_s_err"] > 0)]
    try:
        return points, extrapolate_hard_limit(ok["t_contact"], ok["Q_s"], ok["Q_s_err"], degree)
    except ValueError:
        return points, None


@dataclass(frozen=True)
class Verdict:
    """The verdict of one profile (module notes).

    beds: one row per bed with every per-bed quantity (columns Q_<variant>,
    Q_scene (LIGGGHTS at t_s), Q_hard, and for each ratio or factor NAME its
    value NAME and error NAME_err); rows: one row per ratio or factor (kind,
    name, text, value, error, n_beds, dof, lo, hi, z, verdict,
    of_means, of_means_err, note); limits: bed_limits; points, limit: the
    route of mean_limit."""
    beds: pd.DataFrame
    rows: pd.DataFrame
    limits: pd.DataFrame
    points: pd.DataFrame
    limit: HardLimit | None

    def value(self, name: str) -> pd.Series:
        sel = self.rows[self.rows["name"] == name]
        if not len(sel):
            raise KeyError(f"no ratio or factor {name!r}: {self.rows['name'].tolist()}")
        return sel.iloc[0]


def _mean(per_bed: pd.DataFrame, name: str) -> tuple[ReplicaMean, str]:
    """combine_replicas over the beds where `name` is defined."""
    v = per_bed[name].to_numpy(float)
    e = per_bed[f"{name}_err"].to_numpy(float)
    ok = np.isfinite(v) & np.isfinite(e)
    note = "" if ok.all() else f"{int((~ok).sum())} of {len(v)} beds undefined (a run missing " \
                                "or without transport)"
    return combine_replicas(v[ok], e[ok]), note


TEXT = {"scene": "edmd / LIGGGHTS, as the scene sets them: Q_own / Q_L(t_s)",
        "matched": "edmd / LIGGGHTS, matched collision parameters: Q_m / Q_L(t_s)",
        "hard": "edmd / LIGGGHTS' hard limit, matched: Q_m / Q_L(0)",
        "hard_own": "edmd / LIGGGHTS' hard limit, scene's rule: Q_own / Q_L(0)",
        "rule": "collision rule (edmd alone): Q_own / Q_m",
        "softness": "softness (LIGGGHTS alone): Q_L(0) / Q_L(t_s)"}


def why_they_differ(edmd: pd.DataFrame, liggghts: pd.DataFrame, t_scene: float,
                    confidence: float = CONFIDENCE, degree="auto") -> Verdict:
    """The verdict of one profile (module notes).

    edmd: one row per run, columns seed, variant ('own', 'matched', or
    another variant's name), Q_s, Q_s_err; liggghts: one row per run at the
    study's time step, columns seed, t_contact, Q_s, Q_s_err; t_scene: the
    scene's contact duration (one of liggghts' t_contact)."""
    limits = bed_limits(liggghts, t_scene, degree)
    beds = limits[["seed", "Q_scene", "Q_scene_err", "Q_hard", "Q_hard_err", "F_soft",
                   "F_soft_err"]].rename(columns={"F_soft": "softness",
                                                  "F_soft_err": "softness_err"})
    variants = list(dict.fromkeys(edmd["variant"]))
    for v in variants:  # a failed run is a NaN flux: its bed drops out of that variant only
        runs = edmd[edmd["variant"] == v].drop_duplicates("seed")
        beds = beds.merge(pd.DataFrame({"seed": runs["seed"].to_numpy(),
                                        f"Q_{v}": runs["Q_s"].to_numpy(float),
                                        f"Q_{v}_err": runs["Q_s_err"].to_numpy(float)}),
                          on="seed", how="outer")
    beds = beds.sort_values("seed").reset_index(drop=True)

    def per_bed(name, a, b):
        values = [ratio(r[a], r[f"{a}_err"], r[b], r[f"{b}_err"]) for _, r in beds.iterrows()]
        beds[name] = [v for v, _ in values]
        beds[f"{name}_err"] = [e for _, e in values]

    need = [("scene", "Q_own", "Q_scene"), ("matched", "Q_matched", "Q_scene"),
            ("hard", "Q_matched", "Q_hard"), ("hard_own", "Q_own", "Q_hard"),
            ("rule", "Q_own", "Q_matched"), ("softness", "Q_hard", "Q_scene")]
    texts = dict(TEXT)
    others = [v for v in variants if v not in (OWN, MATCHED)]
    for v in others:
        need += [(f"variant_{v}", f"Q_{v}", "Q_matched"), (f"hard_{v}", f"Q_{v}", "Q_hard")]
        texts[f"variant_{v}"] = f"edmd variant '{v}' against the matched rule: Q_{v} / Q_m"
        texts[f"hard_{v}"] = f"edmd variant '{v}' / LIGGGHTS' hard limit: Q_{v} / Q_L(0)"
    for name, a, b in need:
        if a in beds and b in beds and name != "softness":  # softness: from bed_limits
            per_bed(name, a, b)
    means = {}
    for q in ["Q_scene", "Q_hard"] + [f"Q_{v}" for v in variants]:
        if q in beds:
            means[q], _ = _mean(beds, q)
    rows = []
    order = ["scene", "matched", "hard", "hard_own"] + [f"hard_{v}" for v in others] + \
        ["rule", "softness"] + [f"variant_{v}" for v in others]
    for name in order:
        if name not in beds:
            continue
        est, note = _mean(beds, name)
        lo, hi = est.interval(confidence)
        kind = "factor" if name in ("rule", "softness") or name.startswith("variant_") \
            else "ratio"
        if est.n == 0:
            verdict = "undecided"
        elif est.n < 2:
            verdict = "undecided"  # one bed: the scatter between beds is not measured
            note = (note + "; " if note else "") + "one bed: no interval"
        else:
            excludes = not (lo <= 1.0 <= hi)
            if kind == "factor":
                verdict = "measured" if excludes else "not resolved"
            elif name == "hard" or name in (f"hard_{v}" for v in others):
                verdict = "unexplained" if excludes else "none left"  # what is left over
            else:
                verdict = "differ" if excludes else "agree"
        a, b = next((a, b) for n, a, b in need if n == name)
        om, ome = ratio(means[a].mean, means[a].error, means[b].mean, means[b].error) \
            if a in means and b in means else (math.nan, math.nan)
        rows.append({"kind": kind, "name": name, "text": texts[name], "value": est.mean,
                     "error": est.error, "n_beds": est.n, "dof": est.dof, "lo": lo, "hi": hi,
                     "z": abs(est.mean - 1.0) / est.error if est.error > 0 else math.nan,
                     "verdict": verdict, "of_means": om, "of_means_err": ome, "note": note})
    points, limit = mean_limit(liggghts, degree)
    return Verdict(beds, pd.DataFrame(rows), limits, points, limit)


def bed_scatter_fraction(verdict: Verdict, name: str) -> float:
    """The relative bed-to-bed scatter sigma_b / mean of a ratio of the
    verdict (0 when its scatter is within the runs' own errors, NaN when it
    was not measured): what one run's error bar misses at other u*."""
    if name not in verdict.beds:
        return math.nan
    est, _ = _mean(verdict.beds, name)
    if est.n < 2 or not est.mean > 0:
        return math.nan
    return est.bed_scatter / est.mean if math.isfinite(est.bed_scatter) else math.nan


def widened(value: float, error: float, fraction: float) -> float:
    """A one-bed error bar with a relative bed scatter added in quadrature."""
    if not math.isfinite(fraction):
        return error
    return math.hypot(error, fraction * value)


def timestep_check(runs: pd.DataFrame, confidence: float = CONFIDENCE) -> dict:
    """Q_s at a smaller time step against the study's, on the same beds.
    runs: one row per bed, columns Q_ref, Q_ref_err (the study's time step),
    Q_s, Q_s_err (the smaller one).  Per bed r = Q_s / Q_ref, combined over
    the beds (combine_replicas): two runs on one bed differ by the run-to-run
    scatter, which their own error bars miss, and that scatter between the
    beds' ratios enters the error.  change = mean r - 1 with its interval;
    converged when the interval holds 0 (None with fewer than two beds), and
    bound: the largest |change| the interval allows."""
    values = [ratio(r["Q_s"], r["Q_s_err"], r["Q_ref"], r["Q_ref_err"])
              for _, r in runs.iterrows()]
    v = np.array([a for a, _ in values], float)
    e = np.array([b for _, b in values], float)
    ok = np.isfinite(v) & np.isfinite(e)
    est = combine_replicas(v[ok], e[ok])
    if est.n == 0:
        return {"change": math.nan, "change_err": math.nan, "lo": math.nan, "hi": math.nan,
                "n_beds": 0, "converged": None, "bound": math.nan}
    lo, hi = est.interval(confidence)
    converged = bool(lo <= 1.0 <= hi) if est.n >= 2 else None
    return {"change": est.mean - 1.0, "change_err": est.error, "lo": lo - 1.0, "hi": hi - 1.0,
            "n_beds": est.n, "converged": converged,
            "bound": max(abs(lo - 1.0), abs(hi - 1.0)) if est.n >= 2 else math.nan}
