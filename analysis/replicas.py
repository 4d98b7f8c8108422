"""Replicas: a flux-law point (engine, profile, u*) as the mean over independent
beds, with an error bar that holds the bed-to-bed scatter.

Replica i (a bed of another seed) gives a plateau mean m_i with its
autocorrelation error e_i (analysis.saturation).  Write m_i = mu + b_i + w_i:
b_i the bed's own offset, of variance sigma_b^2 (the scatter between beds),
w_i the run's sampling noise, of variance e_i^2.  The point is the plain mean
m = (1/n) sum m_i: every bed counts alike, because the quantity wanted is the
mean over beds (weights 1/e_i^2 would favour the quieter beds, and be wrong
as soon as sigma_b dominates).  Its variance is

    Var(m) = (sigma_b^2 + <e^2>) / n,      <e^2> = (1/n) sum e_i^2.

What is combined, and why:

- The scatter between replicas, s^2 = 1/(n-1) sum (m_i - m)^2, has expectation
  sigma_b^2 + <e^2> exactly (also for unequal e_i): it already holds the
  within-run noise.  s^2 / n is the unbiased estimate of Var(m); adding the
  e_i on top would count the within-run noise twice.
- The within-run errors still carry information: sigma_b^2 >= 0, so Var(m) is
  at least <e^2> / n.  With few replicas s^2 often falls below <e^2> by
  chance (for n = 3 one time in four when sigma_b = 0).  The estimate is
  therefore the one-way random-effects moment estimate with the between-bed
  variance truncated at zero (as DerSimonian & Laird, Controlled Clinical
  Trials 7, 177, 1986, do for meta-analysis):

      sigma_b^2 = max(0, s^2 - <e^2>),   error = sqrt(max(s^2, <e^2>) / n).

- s^2 has only n - 1 degrees of freedom, so a confidence interval takes the
  Student-t factor t_{n-1}: m +- t_{n-1, (1+c)/2} error.  For n = 3 the 95 %
  factor is 4.30; for n = 2 it is 12.7, which is what one degree of freedom
  honestly allows.  With the floor the interval covers at least its nominal
  rate (exactly nominal when sigma_b >> e; more when the within-run errors
  dominate).  tests/test_replicas.py checks the coverage on AR(1) series
  around bed means drawn with a known spread.
- n = 1: the scatter between beds is not measured at all.  The error given is
  the run's own e_1, marked incomplete (``complete`` False), and its interval
  is infinite: no claim is made that the bed-to-bed scatter is small.

Pooling the bed scatter over a flux law (``pool_bed_scatter``).  With 3
replicas each point's error is itself uncertain by about 50 % (2 degrees of
freedom), and a weighted fit on such errors gives a point whose scatter
came out small by chance too much weight: on synthetic flux laws (6 points,
3 replicas, 15 % bed scatter) the 95 % profile intervals of u_t and alpha
then cover only 90-92 % of the time.  The relative bed scatter, sigma_b / Q,
is pooled over the law's points instead,

    c^2 = sum_j (n_j - 1) (s_j^2 - <e^2>_j) / m_j^2 / sum_j (n_j - 1),   c^2 >= 0,

with sum_j (n_j - 1) degrees of freedom (12 for 6 points of 3), and each
point's fit error is sqrt((c^2 m_j^2 + <e^2>_j) / n_j).  This assumes the
relative scatter is alike at all u* of a law; where it is not (synthetic
test: c growing as Q^-1/2 towards the threshold) the intervals over-cover
(96-99 %) rather than under-cover.  Points that are excluded or single, and
points whose flux is not well measured (m_j below 5 times the runs' own
errors, as at rest or just above the threshold, where (s_j^2 - <e^2>_j) /
m_j^2 is noise over a tiny m_j^2), take no part in c but get a fit error
from it.  Nor do intermittent points, where transport stopped on some of the
beds (``n_stopped``: replicas whose own flux is not above 5 times its own
error) and ran on the others: their scatter is that of stopping or not, not
the relative scatter of the law's flux (on the default sweep's LIGGGHTS log
law one such point of 8, with a bed at Q = 0 beside two at 0.35, raised c
from 0.07 to 0.32, and every point's fit error with it).  Such a point's fit
error is its own error, or the pooled one if larger, so that its large
scatter weighs it down and a small one by chance does not weigh it up.

Units are those of the values given (Q in mean-grain masses per t0 per d).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

CONFIDENCE = 0.95


@dataclass(frozen=True)
class ReplicaMean:
    """The mean over n replicas and its one-sigma error (module notes).

    scatter_error: s / sqrt(n) (NaN for n = 1); within_error: sqrt(<e^2> / n);
    error: sqrt(max(s^2, <e^2>) / n), or e_1 for n = 1; bed_scatter: the
    estimated sigma_b (NaN for n = 1); dof: n - 1; complete: the bed-to-bed
    scatter was measured (n >= 2)."""
    mean: float
    error: float
    n: int
    scatter_error: float
    within_error: float
    bed_scatter: float
    dof: int

    @property
    def complete(self) -> bool:
        return self.n >= 2

    def t_factor(self, confidence: float = CONFIDENCE) -> float:
        """Student-t factor of a two-sided interval; infinite for n = 1."""
        if self.dof < 1:
            return math.inf
        return float(stats.t.ppf(0.5 + confidence / 2, self.dof))

    def interval(self, confidence: float = CONFIDENCE) -> tuple[float, float]:
        half = self.t_factor(confidence) * self.error
        return self.mean - half, self.mean + half

    @property
    def note(self) -> str:
        if self.n == 0:
            return "no replica"
        if self.n == 1:
            return ("1 replica: the bed-to-bed scatter is not measured; the error is the run's "
                    "own autocorrelation error and understates the uncertainty")
        text = f"{self.n} replicas"
        if self.n == 2:
            text += f" (1 degree of freedom: 95 % interval = {self.t_factor():.3g} errors)"
        if self.scatter_error < self.within_error:
            text += "; scatter below the runs' own errors: error from the runs' errors"
        return text


def combine_replicas(means, errors) -> ReplicaMean:
    """The mean over replicas and its error (module notes).  means: each
    replica's plateau mean; errors: each one's autocorrelation error (a
    non-finite error is an error bar that is missing: it makes the within-run
    part unknown, hence infinite)."""
    m = np.asarray(means, float)
    e = np.asarray(errors, float)
    if m.shape != e.shape:
        raise ValueError(f"means and errors differ in length ({m.size} and {e.size})")
    n = int(m.size)
    if n == 0:
        return ReplicaMean(math.nan, math.inf, 0, math.nan, math.inf, math.nan, 0)
    if not np.all(np.isfinite(m)):
        raise ValueError(f"replica means must be finite: {m.tolist()}")
    within2 = float(np.mean(e ** 2)) if np.all(np.isfinite(e)) else math.inf
    mean = float(m.mean())
    if n == 1:
        return ReplicaMean(mean, math.sqrt(within2), 1, math.nan, math.sqrt(within2),
                           math.nan, 0)
    s2 = float(m.var(ddof=1))
    bed2 = max(0.0, s2 - within2) if math.isfinite(within2) else math.nan
    return ReplicaMean(mean, math.sqrt(max(s2, within2) / n), n, math.sqrt(s2 / n),
                       math.sqrt(within2 / n), math.sqrt(bed2) if math.isfinite(bed2)
                       else math.nan, n - 1)


POINT_KEYS = ("engine", "profile", "u_star")
STOPPED_SIGNIFICANCE = 5.0  # a run's flux at most 5 times its own error: transport stopped


def replica_points(runs: pd.DataFrame, keys=POINT_KEYS, value: str = "Q_s",
                   error: str = "Q_s_err", exclude: str = "exclude",
                   min_replicas: int = 2, confidence: float = CONFIDENCE) -> pd.DataFrame:
    """One row per point from one row per run.

    runs: the columns ``keys`` (the point a run belongs to), ``value`` and
    ``error`` (the run's plateau mean and its autocorrelation error), and
    optionally ``exclude``: why a run is left out ('' or missing: it counts),
    e.g. 'not saturated' or 'bed exhausted: ...'.

    Each point is combined from its runs that count (``combine_replicas``).
    A point with fewer than ``min_replicas`` such runs is itself excluded:
    its ``excluded`` column gives the reasons of its runs (each reason once,
    with how many runs gave it); such a point still has a value (the mean of
    all its runs, for the chart to show) but must not be fitted.

    Columns of the result: keys, then value, error (the combined one-sigma
    error), n_replicas (runs combined), n_runs (all runs of the point),
    ``{value}_scatter_err``, ``{value}_within_err``, bed_scatter, dof,
    ``{value}_lo`` and ``{value}_hi`` (Student-t interval at ``confidence``;
    infinite for one replica), complete, excluded ('' when the point is fitted),
    n_stopped (runs combined whose value is at most STOPPED_SIGNIFICANCE times
    their error: transport stopped there), note.
    """
    keys = list(keys)
    missing = [c for c in keys + [value, error] if c not in runs.columns]
    if missing:
        raise ValueError(f"runs lack the columns {missing}")
    rows = []
    for point, group in runs.groupby(keys, sort=True, dropna=False):
        point = point if isinstance(point, tuple) else (point,)
        why = group[exclude].fillna("").astype(str) if exclude in group.columns \
            else pd.Series("", index=group.index)
        finite = np.isfinite(group[value].to_numpy(float))
        why = why.where(finite | (why != ""), f"no {value}")
        use = group[why == ""]
        counts = why[why != ""].value_counts()
        reasons = "; ".join(f"{reason} ({k} of {len(group)})" for reason, k in counts.items())
        excluded = ""
        if len(use) < min_replicas:
            excluded = reasons or f"{len(use)} replicas"
            if len(use):
                excluded += f"; {len(use)} usable, {min_replicas} needed"
            use = group[finite]  # shown on the chart, not fitted
        est = combine_replicas(use[value].to_numpy(float), use[error].to_numpy(float))
        lo, hi = est.interval(confidence)
        stopped = int(np.sum(use[value].to_numpy(float)
                             <= STOPPED_SIGNIFICANCE * use[error].to_numpy(float)))
        note = est.note
        if 0 < stopped < est.n:
            note += f"; transport stopped on {stopped} of {est.n} beds"
        if reasons and not excluded:
            note += f"; left out: {reasons}"
        rows.append(dict(zip(keys, point)) | {
            value: est.mean, error: est.error, "n_replicas": est.n, "n_runs": len(group),
            f"{value}_scatter_err": est.scatter_error, f"{value}_within_err": est.within_error,
            "bed_scatter": est.bed_scatter, "dof": est.dof, f"{value}_lo": lo,
            f"{value}_hi": hi, "complete": est.complete, "excluded": excluded,
            "n_stopped": stopped, "note": note})
    columns = keys + [value, error, "n_replicas", "n_runs", f"{value}_scatter_err",
                      f"{value}_within_err", "bed_scatter", "dof", f"{value}_lo", f"{value}_hi",
                      "complete", "excluded", "n_stopped", "note"]
    return pd.DataFrame(rows, columns=columns)


LAW_KEYS = ("engine", "profile")
POOL_MIN_SIGNIFICANCE = 5.0  # a point joins the pool if its flux exceeds 5 times its runs' errors


def pool_bed_scatter(points: pd.DataFrame, by=LAW_KEYS, value: str = "Q_s") -> pd.DataFrame:
    """The points of ``replica_points`` with the relative bed scatter pooled
    over each flux law (the groups ``by``; module notes).  Adds the columns
    bed_scatter_rel (c, the pooled sigma_b / Q), pooled_dof and
    ``{value}_err_fit``, the error the fit should use; ``{value}_err`` (the
    point's own) is kept for tables and charts.  A law without any point of
    2 or more replicas has c = NaN, and its fit errors are the points' own."""
    out = points.copy()
    out["bed_scatter_rel"] = math.nan
    out["pooled_dof"] = 0
    out[f"{value}_err_fit"] = out[f"{value}_err"]
    for _, group in out.groupby(list(by), sort=False, dropna=False):
        n = group["n_replicas"].to_numpy(float)
        m = group[value].to_numpy(float)
        s2 = group[f"{value}_scatter_err"].to_numpy(float) ** 2 * n
        e2 = group[f"{value}_within_err"].to_numpy(float) ** 2 * n
        stopped = (group["n_stopped"].to_numpy(float) if "n_stopped" in group.columns
                   else np.zeros(len(group)))
        intermittent = (stopped > 0) & (stopped < n)
        # only points whose flux is well measured say anything about its relative
        # scatter: near the threshold (s^2 - <e^2>) / m^2 is noise over a tiny m^2,
        # and where some beds stopped it is the scatter of stopping (module notes)
        use = ((group["excluded"].fillna("") == "").to_numpy() & (n >= 2) & ~intermittent
               & np.isfinite(s2) & np.isfinite(e2) & (m > POOL_MIN_SIGNIFICANCE * np.sqrt(e2)))
        dof = int(np.sum(n[use] - 1))
        if dof == 0:
            continue
        c2 = max(0.0, float(np.sum((n[use] - 1) * (s2[use] - e2[use]) / m[use] ** 2)) / dof)
        err = np.sqrt((c2 * m ** 2 + e2) / np.maximum(n, 1))
        err = np.where(intermittent, np.fmax(err, group[f"{value}_err"].to_numpy(float)), err)
        out.loc[group.index, "bed_scatter_rel"] = math.sqrt(c2)
        out.loc[group.index, "pooled_dof"] = dof
        out.loc[group.index, f"{value}_err_fit"] = np.where(np.isfinite(err), err,
                                                           group[f"{value}_err"])
    return out
