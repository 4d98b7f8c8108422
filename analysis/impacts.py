"""Binary impacts: restitution coefficients, Walton's rule, its fit, the chart.

Pure functions of arrays and tables (no engine); pycoupling.impacts drives
the engines and calls them.  Units of MODEL.md (velocities in sqrt(g d)).

Definitions (Foerster, Louge, Chang & Allia, Phys. Fluids 6, 1108, 1994;
Walton 1993; Maw, Barber & Fawcett, Wear 38, 101, 1976).  For grains i and
j with n the unit vector from j to i at first contact and t = z x n:
    g_n = (v_i - v_j) . n,   g_t = (v_i - v_j) . t - (a_i w_i + a_j w_j),
the normal and the contact-point tangential relative velocity.  An impact
has tan psi = |g_t| / |g_n| (psi: the angle between the relative velocity at
contact and the normal) and
    e_n = -g_n' / g_n,   beta = -g_t' / g_t
with primes after the contact.  Walton's rule, used by the event-driven
engine, is
    beta = min(beta0, -1 + mu (1 + r) (1 + 1/q) / tan psi),   e_n = r,
the first branch sticking (tangential restitution beta0), the second
sliding (Coulomb's law throughout the contact, for I = q m a^2).  The
sliding branch with the measured e_n in place of r is Coulomb's limit,
which any contact law with Coulomb friction mu obeys when the contact
point slides throughout.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

#: the impact speed (sqrt(g d)) of the matched parameters' fit: a grain
#: hopping a few diameters lands at about sqrt(2 g h), 1 to 3 sqrt(g d)
TYPICAL_SPEED = 1.0


def contact_velocities(dvx, dvy, w_i, w_j, a_i, a_j, nx, ny):
    """(g_n, g_t): normal and contact-point tangential relative velocity of
    grain i against grain j (module docstring); dv = v_i - v_j, n from j to i."""
    tx, ty = -np.asarray(ny), np.asarray(nx)
    g_n = dvx * nx + dvy * ny
    g_t = dvx * tx + dvy * ty - (a_i * w_i + a_j * w_j)
    return g_n, g_t


def restitution_coefficients(g_n, g_t, g_n_after, g_t_after, tan_psi):
    """(e_n, beta) = (-g_n'/g_n, -g_t'/g_t); beta is NaN for head-on impacts
    (tan psi = 0: g_t = 0 and no tangential restitution is defined)."""
    g_n, g_t = np.asarray(g_n, float), np.asarray(g_t, float)
    e_n = -np.asarray(g_n_after) / g_n
    oblique = np.asarray(tan_psi) > 0
    beta = np.where(oblique, -np.asarray(g_t_after) / np.where(oblique, g_t, 1.0), np.nan)
    return e_n, beta


def coulomb_beta(tan_psi, e_n, mu, q):
    """Coulomb's limit -1 + mu (1 + e_n)(1 + 1/q) / tan psi (sliding
    throughout the contact); +inf at tan psi = 0."""
    tan_psi = np.asarray(tan_psi, float)
    with np.errstate(divide="ignore"):
        return -1.0 + mu * (1.0 + np.asarray(e_n)) * (1.0 + 1.0 / q) / tan_psi


def walton_beta(tan_psi, r, mu, beta0, q):
    """Walton's rule: beta = min(beta0, Coulomb's limit with e_n = r)."""
    return np.minimum(beta0, coulomb_beta(tan_psi, r, mu, q))


def sliding_threshold(r, mu, beta0, q):
    """tan psi above which Walton's rule slides: mu (1 + r)(1 + 1/q) / (1 + beta0)."""
    return mu * (1.0 + r) * (1.0 + 1.0 / q) / (1.0 + beta0) if beta0 > -1 else math.inf


@dataclass(frozen=True)
class WaltonFit:
    """Walton's (r, mu, beta0) fitted to measured impacts at one speed.

    r is the mean head-on e_n (tan psi = 0) at that speed; (mu, beta0)
    minimise sum (beta_measured - walton_beta)^2 over its oblique impacts;
    *_err are the least-squares standard errors scaled by the residual
    variance (the misfit of the rule's form dominates, not noise); rms is
    the root-mean-square residual in beta; n the impacts used.
    """
    restitution: float
    friction: float
    beta0: float
    q: float
    speed: float
    rms: float
    n: int
    friction_err: float
    beta0_err: float

    def beta(self, tan_psi):
        return walton_beta(tan_psi, self.restitution, self.friction, self.beta0, self.q)

    def as_dict(self) -> dict:
        return {"restitution": self.restitution, "friction": self.friction, "beta0": self.beta0,
                "q": self.q, "speed": self.speed, "rms_beta": self.rms, "n_impacts": self.n,
                "friction_err": self.friction_err, "beta0_err": self.beta0_err}


def _at_speed(frame: pd.DataFrame, speed: float) -> pd.DataFrame:
    return frame[np.isclose(frame["speed"], speed) & frame["contact_ended"].astype(bool)]


def head_on_restitution(frame: pd.DataFrame, speed: float = TYPICAL_SPEED) -> float:
    """Mean e_n of the finished head-on impacts at `speed` (ValueError if none)."""
    head_on = _at_speed(frame, speed)
    head_on = head_on[head_on["tan_psi"] == 0]
    if not len(head_on):
        raise ValueError(f"no finished head-on impact (tan psi = 0) at speed {speed:g} "
                         "sqrt(g d): r cannot be measured")
    return float(np.mean(head_on["e_n"]))


def fit_walton(frame: pd.DataFrame, q: float, speed: float = TYPICAL_SPEED) -> WaltonFit:
    """Fit Walton's rule to the impacts of `frame` at impact speed `speed`.

    frame: columns speed, tan_psi, e_n, beta, contact_ended (impacts whose
    contact did not end are left out).  r = head_on_restitution; then
    (mu, beta0) by least squares in beta over tan psi > 0, e_n fixed at r.
    Raises ValueError when fewer than three oblique impacts are usable.
    """
    r = head_on_restitution(frame, speed)
    sel = _at_speed(frame, speed)
    oblique = sel[(sel["tan_psi"] > 0) & np.isfinite(sel["beta"])]
    if len(oblique) < 3:
        raise ValueError(f"{len(oblique)} oblique impacts at speed {speed:g}: at least 3 "
                         "are needed to fit (mu, beta0)")
    x = oblique["tan_psi"].to_numpy(float)
    y = oblique["beta"].to_numpy(float)

    def residuals(p):
        return walton_beta(x, r, p[0], p[1], q) - y

    # start from the sticking plateau (smallest angles) and the sliding tail
    beta0_start = float(np.clip(y[np.argmin(x)], -0.99, 0.99))
    tail = x >= np.quantile(x, 0.75)
    mu_start = float(np.clip(np.mean((1.0 + y[tail]) * x[tail]) / ((1 + r) * (1 + 1 / q)),
                             1e-3, 10.0))
    sol = least_squares(residuals, [mu_start, beta0_start], bounds=([0.0, -1.0], [10.0, 1.0]))
    dof = max(len(x) - 2, 1)
    variance = float(np.sum(sol.fun ** 2)) / dof
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * variance
        errs = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        errs = np.array([math.nan, math.nan])
    return WaltonFit(r, float(sol.x[0]), float(sol.x[1]), q, speed,
                     float(np.sqrt(np.mean(sol.fun ** 2))), len(x), float(errs[0]),
                     float(errs[1]))


def beta_misfit(frame: pd.DataFrame, r: float, mu: float, beta0: float, q: float,
                speed: float = TYPICAL_SPEED) -> float:
    """RMS of measured beta minus Walton's rule (r, mu, beta0) over the
    finished oblique impacts at `speed`; the reverse mapping minimises it."""
    sel = _at_speed(frame, speed)
    sel = sel[sel["tan_psi"] > 0]
    if not len(sel):
        return math.inf
    diff = sel["beta"].to_numpy(float) - walton_beta(sel["tan_psi"].to_numpy(float), r, mu,
                                                     beta0, q)
    return float(np.sqrt(np.mean(diff ** 2)))


# -- the chart -------------------------------------------------------------------
SPEED_COLORS = ("tab:green", "tab:blue", "tab:red", "tab:purple", "tab:orange", "tab:brown")
ENGINE_MARKERS = {"edmd": "o", "liggghts": "s"}
ENGINE_COLORS = {"edmd": "k", "liggghts": "tab:red"}


def impact_chart(frame: pd.DataFrame, path: Path, rules: dict[str, dict], title: str) -> Path:
    """Three panels: beta against tan psi (Foerster et al. 1994, Maw, Barber &
    Fawcett 1976), e_n against tan psi, and head-on e_n against impact speed.

    frame: columns engine, target, speed, tan_psi, e_n, beta, contact_ended
    (one or several engines; any engine name); rules: label -> dict(r, mu,
    beta0, q), each drawn as Walton's rule (left) and its r (middle, right).
    Colour: impact speed; filled markers: grain on grain; open: onto a fixed
    grain; marker shape: engine.  Impacts whose contact did not end are left
    out (they have no e_n or beta).  Writes one PNG atomically, returns its path.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = frame[frame["contact_ended"].astype(bool)]
    speeds = sorted(done["speed"].unique())
    colors = {s: SPEED_COLORS[k % len(SPEED_COLORS)] for k, s in enumerate(speeds)}
    fig, (left, middle, right) = plt.subplots(1, 3, figsize=(15, 4.8),
                                              gridspec_kw={"width_ratios": [1.5, 1.2, 0.8]})
    for (engine, target, speed), group in done.groupby(["engine", "target", "speed"]):
        marker = ENGINE_MARKERS.get(engine, "^")
        face = colors[speed] if target == "grain" else "none"
        oblique = group[group["tan_psi"] > 0]
        style = dict(ls="none", marker=marker, ms=5, mec=colors[speed], mfc=face)
        left.plot(oblique["tan_psi"], oblique["beta"],
                  label=f"{engine}, {target}, |g| = {speed:g}", **style)
        middle.plot(group["tan_psi"], group["e_n"], **style)
    head_on = done[done["tan_psi"] == 0]
    for (engine, target), group in head_on.groupby(["engine", "target"]):
        group = group.sort_values("speed")
        right.plot(group["speed"], group["e_n"], marker=ENGINE_MARKERS.get(engine, "^"), ms=6,
                   lw=0.8, color=ENGINE_COLORS.get(engine, "tab:gray"),
                   mfc="none" if target == "fixed" else None, label=f"{engine}, {target}")
    x_max = max(20.0, float(done["tan_psi"].max()) if len(done) else 20.0)
    x = np.linspace(1e-3, x_max, 800)
    styles = ["-", "--", ":", "-."]
    for k, (label, p) in enumerate(rules.items()):
        ls = styles[k % len(styles)]
        left.plot(x, walton_beta(x, p["r"], p["mu"], p["beta0"], p["q"]), color="k", ls=ls,
                  lw=1.2, label=f"Walton, {label}: r = {p['r']:.3g}, mu = {p['mu']:.3g}, "
                                f"beta0 = {p['beta0']:.3g}")
        for ax in (middle, right):
            ax.axhline(p["r"], color="k", ls=ls, lw=1.0)
    left.set_xlabel("tan psi = |g_t| / |g_n| before")
    left.set_ylabel("beta = -g_t' / g_t (contact point, with spin)")
    left.set_ylim(-1.05, 1.05)
    left.set_xlim(0, x_max * 1.02)
    left.axhline(0, color="0.7", lw=0.5)
    middle.set_xlabel("tan psi")
    middle.set_ylabel("e_n = -g_n' / g_n (impact normal)")
    middle.set_ylim(min(-0.05, float(done["e_n"].min()) - 0.05) if len(done) else -0.05, 1.05)
    right.set_xscale("log")
    right.set_xlabel("impact speed |g| (sqrt(g d))")
    right.set_ylabel("head-on e_n")
    right.set_ylim(0, 1.05)
    if len(head_on):
        right.legend(fontsize=7, loc="lower left")
    handles, labels = left.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, -0.02 - 0.035 * (len(labels) // 4)))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.png")
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)
    return path
