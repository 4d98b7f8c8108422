"""Where methods fail: the outcome of one run, measured from what the run left
behind (its summary.json, its Q_s against a reference run's, the largest
overlap of its last snapshot), in one of the categories below.

Order of ``classify_outcome`` (the first that applies wins):

1. no summary, or a run still marked running: 'missing';
2. a failed run, by the name of the error class that the engine raised,
   recorded in its summary.json as ``error_type`` (pycoupling.errors; never by
   the message text): 'refused' (RefusedError: LIGGGHTS' check before it
   starts, dt above 1/8 of the shortest expected contact), 'collapse'
   (InelasticCollapseError), 'stall' (StallError: the clock stalled),
   'overlap' (OverlapError), 'lost' (LostGrainsError: grains lost by LIGGGHTS
   or fallen through the event-driven bottom), 'blowup' (BlowUpError: kinetic
   energy above the watchdog's limit), 'timeout' (WallClockError:
   run.wall_time_limit), else 'failed';
3. a finished run: 'overlap' when its largest overlap exceeds
   OVERLAP_LIMIT (a fraction of the pair's mean diameter), 'wrong_flux' when
   its Q_s differs from the reference's by more than WRONG_FLUX_Z error bars
   of the difference *and* by more than WRONG_FLUX_FRACTION of the
   reference, else 'ok'.  Without a reference Q_s (the reference failed) the
   flux is not judged.
"""
from __future__ import annotations

import math

import numpy as np

CATEGORIES = ("ok", "wrong_flux", "overlap", "collapse", "stall", "lost", "refused", "blowup",
              "timeout", "failed", "missing")
CATEGORY_TEXT = {
    "ok": "ok", "wrong_flux": "wrong flux", "overlap": "large overlap",
    "collapse": "inelastic collapse", "stall": "clock stalled", "lost": "lost grains",
    "refused": "refused (dt check)", "blowup": "blow-up", "timeout": "timeout",
    "failed": "other failure", "missing": "not run",
}
#: the category of a failed run by its error class (summary.json's error_type)
ERROR_CATEGORY = {"RefusedError": "refused", "InelasticCollapseError": "collapse",
                  "StallError": "stall", "OverlapError": "overlap", "LostGrainsError": "lost",
                  "BlowUpError": "blowup", "WallClockError": "timeout"}
#: a finished soft-sphere run whose largest overlap exceeds this fraction of
#: the pair's mean diameter is not a granular packing any more (DEM practice
#: keeps overlaps at about 1 %; 5 % leaves a margin for the dense bed's weight)
OVERLAP_LIMIT = 0.05
WRONG_FLUX_Z = 3.0
WRONG_FLUX_FRACTION = 0.10


def failure_category(summary: dict) -> str:
    """Category of a failed run from its error_type (step 2)."""
    return ERROR_CATEGORY.get(str(summary.get("error_type") or ""), "failed")


def flux_differs(q: float, q_err: float, q_ref: float, q_ref_err: float,
                 z: float = WRONG_FLUX_Z, fraction: float = WRONG_FLUX_FRACTION) -> bool | None:
    """|q - q_ref| > z sqrt(err^2 + err_ref^2) and > fraction |q_ref|; None when
    a value is missing."""
    vals = (q, q_err, q_ref, q_ref_err)
    if any(v is None or not math.isfinite(float(v)) for v in vals):
        return None
    diff = abs(q - q_ref)
    return bool(diff > z * math.hypot(q_err, q_ref_err) and diff > fraction * abs(q_ref))


def classify_outcome(summary: dict | None, q_s: float = math.nan, q_s_err: float = math.nan,
                     ref_q_s: float = math.nan, ref_q_s_err: float = math.nan,
                     max_overlap: float = math.nan) -> dict:
    """The outcome of one run (module notes).  Returns {category, detail}:
    detail is the reason text of a failure or the measurement that decided."""
    if not summary or summary.get("status") not in ("ok", "failed"):
        return {"category": "missing", "detail": ""}
    if summary["status"] == "failed":
        reason = str(summary.get("reason") or "")
        return {"category": failure_category(summary), "detail": reason.splitlines()[0][:200]
                if reason else ""}
    if math.isfinite(max_overlap) and max_overlap > OVERLAP_LIMIT:
        return {"category": "overlap",
                "detail": f"largest overlap {max_overlap:.3g} d > {OVERLAP_LIMIT:g} d"}
    differs = flux_differs(q_s, q_s_err, ref_q_s, ref_q_s_err)
    if differs:
        return {"category": "wrong_flux",
                "detail": f"Q_s = {q_s:.3g} +- {q_s_err:.2g} against {ref_q_s:.3g} +- "
                          f"{ref_q_s_err:.2g}"}
    detail = "" if differs is not None else "flux not judged (no reference Q_s)"
    return {"category": "ok", "detail": detail}


def max_overlap(x: np.ndarray, y: np.ndarray, diameter: np.ndarray, width: float,
                fixed: np.ndarray | None = None) -> float:
    """Largest overlap (a_i + a_j - r_ij) / ((d_i + d_j)/2) over all pairs of
    disks (x periodic with period `width`, y not), pairs of two fixed grains
    left out; 0 for none, in units of the pair's mean diameter."""
    x, y, d = (np.asarray(a, float) for a in (x, y, diameter))
    n = len(x)
    fixed = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool)
    if n < 2:
        return 0.0
    best = 0.0
    for i in range(n - 1):  # one row at a time: O(n) memory for a few thousand grains
        dx = x[i + 1:] - x[i]
        dx -= width * np.round(dx / width)
        r = np.hypot(dx, y[i + 1:] - y[i])
        s = 0.5 * (d[i] + d[i + 1:])
        ov = (s - r) / s
        if fixed[i]:
            ov = ov[~fixed[i + 1:]]
        if len(ov):
            best = max(best, float(ov.max()))
    return best
