"""Speed against accuracy: the relative error of Q_s of each setting from a
converged reference run, its error bar, the Pareto front of wall time against
error, the cheapest settings within a tolerance, and the settings that do not
change the answer.  Pure functions on tables; drawing is in
analysis.study_charts.

Relative error e = Q / Q_ref - 1, with the errors of both propagated as if
independent (the runs share their initial bed, which correlates them early
and makes this conservative):  sigma_e = |Q / Q_ref| sqrt((s / Q)^2 +
(s_ref / Q_ref)^2)  (s / Q read as s / |Q_ref| when Q = 0).

Replicas (the reference settings on other beds, role 'replica') measure
the spread between runs that one run's error bar misses (slow bursts of
transport in a small box).  The error bars are those of the flux-law points
(analysis.replicas.combine_replicas): with replicas, Q_ref is the mean of the
reference run and its finished replicas, with error sqrt(max(s^2, <e^2>) / n)
(s their sample standard deviation, <e^2> their mean squared own error), and
the bed-to-bed scatter sigma_b = sqrt(max(0, s^2 - <e^2>)) is added in
quadrature to every run's own error bar before propagating: one run on one
bed deviates from the mean over beds by its own noise and its bed's offset.
(s itself would count the runs' own noise twice.)  Without replicas Q_ref is
the reference run's Q_s and sigma_b = 0.

A setting *does not change the answer* when |e| <= AGREE_Z sigma_e.  A
setting is *accurate to tol* when |e| <= tol; *shown* accurate when also
|e| + AGREE_Z sigma_e <= tol (the error bar itself fits inside the
tolerance).  Replicas are never candidates for the front or the cheapest
settings: they are the reference's settings.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from .replicas import combine_replicas

AGREE_Z = 2.0
TOLERANCE = 0.05


def relative_error(q: float, q_err: float, q_ref: float, q_ref_err: float) -> tuple[float, float]:
    """(Q / Q_ref - 1, its one-sigma error), nan when Q_ref is 0 or missing."""
    vals = [q, q_err, q_ref, q_ref_err]
    if any(v is None or not math.isfinite(float(v)) for v in vals) or q_ref == 0:
        return math.nan, math.nan
    ratio = q / q_ref
    rel_q = q_err / abs(q) if q != 0 else q_err / abs(q_ref)
    err = abs(ratio if q != 0 else 1.0) * math.hypot(rel_q, q_ref_err / q_ref)
    return ratio - 1.0, err


def pareto_front(cost, error) -> np.ndarray:
    """Boolean mask of the points no other point dominates: none is at most as
    costly and at most as wrong (|error|) while strictly better in one.  Points
    with a nan cost or error are never on the front."""
    c = np.asarray(cost, float)
    e = np.abs(np.asarray(error, float))
    ok = np.isfinite(c) & np.isfinite(e)
    front = np.zeros(len(c), bool)
    for i in np.flatnonzero(ok):
        dominated = ok & (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        front[i] = not dominated.any()
    return front


def pooled_reference(table: pd.DataFrame) -> tuple[float, float, float]:
    """(Q_ref, its error, sigma_b) from the finished reference and replica rows
    of one engine (module notes; analysis.replicas.combine_replicas): with two
    or more, their mean, its error and the bed-to-bed scatter; with one, its
    Q_s, its error and sigma_b = 0; nan without."""
    rows = table[table["role"].isin(["reference", "replica"]) & (table["state"] == "done")]
    rows = rows[np.isfinite(rows["Q_s"].to_numpy(float))]
    if len(rows) == 0:
        return math.nan, math.nan, math.nan
    est = combine_replicas(rows["Q_s"].to_numpy(float), rows["Q_s_err"].to_numpy(float))
    if est.n == 1:
        return est.mean, est.error, 0.0
    return est.mean, est.error, est.bed_scatter


def accuracy_table(points: pd.DataFrame, tol: float = TOLERANCE) -> pd.DataFrame:
    """Add the error columns to a table of study points (module notes).

    points: engine, label, role ('reference', 'point' or 'replica'), folder,
    state, wall_time_s, Q_s, Q_s_err (settings, saturated and others are
    kept).  Adds Q_ref, Q_ref_err, run_spread (sigma_b), rel_error, rel_error_err,
    agrees, accurate, shown_accurate and pareto (per engine, over finished
    points and the reference; replicas are never candidates).
    """
    frame = points.copy().reset_index(drop=True)
    for col in ("Q_ref", "Q_ref_err", "run_spread", "rel_error", "rel_error_err"):
        frame[col] = math.nan
    for engine, g in frame.groupby("engine"):
        q_ref, q_ref_err, spread = pooled_reference(g)
        frame.loc[g.index, "Q_ref"] = q_ref
        frame.loc[g.index, "Q_ref_err"] = q_ref_err
        frame.loc[g.index, "run_spread"] = spread
        for i, r in g.iterrows():
            if r["state"] != "done":
                continue
            q_err = math.hypot(float(r["Q_s_err"]), spread) if math.isfinite(spread) \
                else math.nan
            if r["role"] == "reference" and spread == 0.0:  # alone: it is Q_ref itself
                rel, rel_err = 0.0, abs(q_ref_err / q_ref) if q_ref else math.nan
            else:
                rel, rel_err = relative_error(float(r["Q_s"]), q_err, q_ref, q_ref_err)
            frame.loc[i, "rel_error"] = rel
            frame.loc[i, "rel_error_err"] = rel_err
    finite = np.isfinite(frame["rel_error"]) & np.isfinite(frame["rel_error_err"])
    frame["agrees"] = [bool(abs(e) <= AGREE_Z * s) if f else None
                       for e, s, f in zip(frame["rel_error"], frame["rel_error_err"], finite)]
    frame["accurate"] = [bool(abs(e) <= tol) if math.isfinite(e) and role != "replica"
                         else None for e, role in zip(frame["rel_error"], frame["role"])]
    frame["shown_accurate"] = [bool(abs(e) + AGREE_Z * s <= tol) if f else None
                               for e, s, f in zip(frame["rel_error"], frame["rel_error_err"],
                                                  finite)]
    frame["pareto"] = False
    for engine, g in frame.groupby("engine"):
        g = g[g["role"] != "replica"]
        frame.loc[g.index, "pareto"] = pareto_front(g["wall_time_s"], g["rel_error"])
    return frame


def replica_spread(table: pd.DataFrame) -> float:
    """The relative bed-to-bed scatter sigma_b / Q_ref, from the reference and
    its replicas (nan: fewer than two finished)."""
    rows = table[table["role"].isin(["reference", "replica"]) & (table["state"] == "done")]
    if len(rows) < 2:
        return math.nan
    q_ref, _, spread = pooled_reference(table)
    return spread / abs(q_ref) if q_ref else math.nan


def cheapest_accurate(table: pd.DataFrame, engine: str) -> pd.Series | None:
    """The cheapest finished point of `engine` with accurate True (the
    reference counts), or None."""
    g = table[(table["engine"] == engine) & (table["accurate"] == True)  # noqa: E712
              & (table["role"] != "replica")]
    g = g[np.isfinite(g["wall_time_s"])]
    if not len(g):
        return None
    return g.sort_values("wall_time_s").iloc[0]


def unchanged_settings(table: pd.DataFrame, engine: str) -> tuple[list[str], list[str]]:
    """(labels of the points that agree with the reference within their error
    bars, labels of those that do not); failed points are in neither."""
    g = table[(table["engine"] == engine) & (table["role"] == "point")]
    same = [r["label"] for _, r in g.iterrows() if r["agrees"] is True]
    differ = [r["label"] for _, r in g.iterrows() if r["agrees"] is False]
    return same, differ


def engine_sentence(table: pd.DataFrame, engine: str, tol: float = TOLERANCE) -> str:
    """One sentence on `engine`: the cheapest tol-accurate settings and the
    settings that do not change the answer."""
    g = table[table["engine"] == engine]
    if not len(g):
        return f"{engine}: no accuracy runs."
    ref = g[g["role"] == "reference"]
    if not len(ref) or ref.iloc[0]["state"] != "done":
        return f"{engine}: the reference run did not finish; nothing to compare with."
    r0 = ref.iloc[0]
    best = cheapest_accurate(table, engine)
    parts = [f"**{engine}** (reference Q_s = {r0['Q_ref']:.4g} +- {r0['Q_ref_err']:.2g}, "
             f"{r0['wall_time_s']:.3g} s a run):"]
    if best is None:
        parts.append(f"no setting is within {tol:.0%}")
    else:
        shown = " (shown: the error bar fits inside)" if best["shown_accurate"] else \
            " (within the tolerance at its central value; its error bar is wider than " \
            "the margin)"
        text = "the reference settings themselves" if best["role"] == "reference" else \
            f"`{best['label']}`"
        parts.append(f"the cheapest settings within {tol:.0%} are {text}: "
                     f"{best['wall_time_s']:.3g} s, error {best['rel_error']:+.1%} "
                     f"+- {best['rel_error_err']:.1%}{shown}")
    spread = replica_spread(g)
    if math.isfinite(spread):
        n_rep = int(((g["role"] == "replica") & np.isfinite(g["rel_error"])).sum())
        parts.append(f"; the reference settings on {n_rep + 1} beds scatter by {spread:.1%} "
                     "between beds (beyond the runs' own errors; added to every error bar; "
                     "Q_ref is their mean)")
    same, differ = unchanged_settings(table, engine)
    parts.append("; settings that do not change the answer within "
                 f"{AGREE_Z:g} error bars: " + (", ".join(f"`{s}`" for s in same) or "none"))
    if differ:
        parts.append("; settings that do: " + ", ".join(f"`{s}`" for s in differ))
    failed = g[g["state"] != "done"]["label"].tolist()
    if failed:
        parts.append("; not finished: " + ", ".join(f"`{s}`" for s in failed))
    return " ".join(parts[:2]) + "".join(parts[2:]) + "."
