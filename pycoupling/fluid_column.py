"""The fluid with feedback: a 1D horizontally averaged momentum balance that the
grains slow (fluid.feedback = 'momentum'; docs/model.md, 'Fluid feedback').

Both engines use this module for the same physics: it holds no engine state,
only numbers (``Column``, made from a scene) and functions on arrays, the
per-grain ones compiled with numba so that an engine's own numba code calls
them at its drag updates.

Heights h = y - y_s above the bed surface.  The grid has nodes
h_k = k dh, k = 0 .. K, from 0 to its top H_g (``Column.top``); cell k is
[h_k, h_k+1).  Above the top the grains' stress is taken constant (the
stress of the grains above the top), which the summary reports.

The grain-borne stress.  Every drag impulse J = m_i dv_x,i that the fluid
gives a grain (at an engine's drag update; for a grain held at rest, its
drag at rest times the interval) is binned by the grain's height
(``deposit``) into per-cell sums B_k = sum J and C_k = sum J (h_i - h_k)/dh,
and into the sums above the top and below the bed (h <= 0: the fluid inside
the bed is at rest, no stress crosses h >= 0 there).  Over a window of
duration W on the bed area A (L x 1 d for a quasi-2D slab, the slab one d
thick; L x D in 3D) the stress that the grains above h take is

    tau_g(h_k) = (1 / (A W)) (sum_{j >= k} B_j + above)      at the nodes,
    tau_g,k    = tau_g(h_k+1) + C_k / (A W)                    its mean over cell k

(the mean over the cell of the exact staircase sum_{h_i > h} J_i: a grain in
cell k counts for the fraction (h_i - h_k)/dh of it).  ``grain_stress``.

The closure (``solve``) gives u_f(h) from tau_f = tau - tau_g, tau_g
piecewise constant (its cell means), exactly per cell:

- log (turbulent): tau = rho_f u*^2 at every height, du/dh =
  sqrt(max(tau_f, 0)/rho_f) / (kappa h) for h > h0, u = 0 below.  With
  r_k = 1 - tau_g,k / tau and c_k = u* sqrt(max(r_k, 0)), in cell k
  u(h) = c_k L(h) - o_k,  L(h) = ln(h/h0)/kappa,
  o_k = sum_{j<k} (c_j+1 - c_j) L(max(h_j+1, h0))  (summation by parts of
  u = sum_j c_j [L] over the cells; continuous at the nodes).  Where
  tau_f < 0 the mixing length form has no real gradient: du/dh = 0.
  With tau_g = 0 every c_k is u* times sqrt(1.0) and o_k = 0: u is
  u* (ln(h/h0)/kappa), the imposed profile to the bit.
- parabolic (laminar film of depth delta): tau(h) = mu (2 u*/d)(1 - h/delta)
  below delta, 0 above, du/dh = tau_f / mu with mu = rho_p d^2 / (18 tau_drag)
  (Stokes), so u(h) = u* h (2 - h/delta) - (A_k + B_k (h - h_k)) in cell k,
  B_k = tau_g,k / mu and A_k = sum_{j<k} B_j dh (plus the clamp below); u is
  constant above delta.  The viscous stress is linear in the shear of either
  sign, so where tau_f < 0 the velocity falls with height; where it would
  turn negative it is held at 0 and the next cell starts from 0 (A_k raised).
  With tau_g = 0, A = B = 0 and u is the imposed profile to the bit.

Evaluation at a grain (``column_velocity``, numba) takes the table (2, K+1)
that ``solve`` returns: row 0 c_k or B_k, row 1 o_k or A_k; index K is
above the top.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .fluid import DRAG_LINEAR, PROFILE_LOG, PROFILE_PARABOLIC, drag_law_code, profile_value

#: fluid.feedback values
FEEDBACK_NONE, FEEDBACK_MOMENTUM = "none", "momentum"
#: slots of the extra sums beside the per-cell ones (``deposit``)
(EXT_ABOVE,     # impulse of grains above the grid's top
 EXT_BELOW,     # impulse of grains at or below the bed surface (h <= 0)
 EXT_STATIC,    # impulse of grains held at rest (asleep, fixed) above the bed
 EXT_TOTAL,     # every impulse, all heights
 N_EXT) = range(5)
#: heights (d) at which the momentum balance is reported (time series, summary)
BALANCE_HEIGHTS = (0.5, 2.0, 5.0)


def particle_density(scene) -> float:
    """rho_p in scene units: the grain of the mean diameter has mass 1, so
    rho_p = 1/V with V = pi/6 d^3 for sphere masses (grains.mass_model =
    'sphere', and always in 3D) or pi/4 d^2 x 1 d for disk masses (a disk is a
    slab one d thick)."""
    if scene.mass_exponent == 3:
        return 6.0 / math.pi
    return 4.0 / math.pi


def bed_area(scene, width: float | None = None) -> float:
    """A: L x 1 d in 2D (the slab one d thick), L x D in 3D."""
    L = scene.width if width is None else float(width)
    return L * (scene.depth if scene.is_3d else 1.0)


@dataclass(frozen=True)
class Column:
    """The numbers of the fluid column of one scene (``column_for``)."""
    profile: int
    u_star: float
    kappa: float
    h0: float
    delta: float
    tau_drag: float
    drag_law: int
    rho_p: float
    rho_f: float
    mu: float
    area: float
    n_cells: int
    dh: float
    top: float

    @property
    def density_ratio(self) -> float:
        return self.rho_p / self.rho_f

    @property
    def bed_stress(self) -> float:
        """tau at the bed, h = 0: rho_f u*^2 (log) or 2 mu u*/d (parabolic)."""
        return float(total_stress(self, 0.0))

    @property
    def nodes(self) -> np.ndarray:
        return np.arange(self.n_cells + 1) * self.dh

    def shields_number(self) -> float:
        """Theta = tau_bed / ((rho_p - rho_f) g d), g = d = 1."""
        return self.bed_stress / (self.rho_p - self.rho_f)


def column_for(scene, width: float | None = None) -> Column:
    """The column of a scene with feedback (width: the bed's, default the
    scene's).  The grid's top H_g is fluid.grid_top, for the parabolic profile
    at most delta; its spacing is H_g / ceil(H_g / fluid.grid_spacing), at most
    fluid.grid_spacing."""
    fl = scene.fluid
    profile = fl.profile_code
    if profile not in (PROFILE_LOG, PROFILE_PARABOLIC):
        raise ValueError(f"fluid.profile = {fl.profile!r} has no fluid column")
    rho_p = particle_density(scene)
    rho_f = rho_p / float(fl.density_ratio)
    top = float(fl.grid_top) if profile == PROFILE_LOG else min(float(fl.grid_top),
                                                                float(fl.delta))
    n = max(1, int(math.ceil(top / float(fl.grid_spacing) - 1e-9)))
    return Column(profile=profile, u_star=float(fl.u_star), kappa=float(fl.kappa),
                  h0=float(fl.h0), delta=float(fl.delta), tau_drag=float(fl.tau),
                  drag_law=drag_law_code(fl), rho_p=rho_p, rho_f=rho_f,
                  mu=stokes_viscosity(rho_p, float(fl.tau)), area=bed_area(scene, width),
                  n_cells=n, dh=top / n, top=top)


def stokes_viscosity(rho_p: float, tau_drag: float, d: float = 1.0) -> float:
    """mu = rho_p d^2 / (18 tau): Stokes drag 3 pi mu d (u - v) on a sphere of
    mass rho_p pi d^3/6 relaxes it in tau."""
    return rho_p * d * d / (18.0 * tau_drag)


def total_stress(col: Column, h):
    """tau(h): rho_f u*^2 (log); mu (2 u*/d)(1 - h/delta) for 0 <= h < delta,
    0 above (parabolic)."""
    h = np.asarray(h, float)
    if col.profile == PROFILE_LOG:
        out = np.full_like(h, col.rho_f * col.u_star * col.u_star)
    else:
        out = np.where(h < col.delta, col.mu * 2.0 * col.u_star * (1.0 - h / col.delta), 0.0)
    return out if out.ndim else float(out)


def relations(scene) -> dict:
    """What fluid.density_ratio, fluid.tau and u* make of the fluid (units of
    d, t0 and the mean grain's mass; docs/model.md): rho_p, rho_f, the Stokes
    viscosity mu and nu = mu/rho_f, the Galileo number sqrt((s-1) g d^3)/nu,
    the stress at the bed and the Shields number."""
    col = column_for(scene)
    s = col.density_ratio
    nu = col.mu / col.rho_f
    out = {"density_ratio": s, "rho_p": col.rho_p, "rho_f": col.rho_f,
           "mu_stokes": col.mu, "nu_stokes": nu,
           "galileo_number": math.sqrt(s - 1.0) / nu,
           "bed_stress": col.bed_stress, "shields_number": col.shields_number(),
           "grid": {"cells": col.n_cells, "spacing": col.dh, "top": col.top}}
    if col.profile == PROFILE_LOG:
        out["bed_stress_formula"] = "rho_f u*^2"
    else:
        out["bed_stress_formula"] = "2 mu u*/d, mu = rho_p d^2/(18 tau)"
    return out


# -- the grains' impulses -------------------------------------------------------
def new_sums(col: Column) -> tuple[np.ndarray, np.ndarray]:
    """Empty sums for ``deposit``: (2, K) per cell (B, C) and the N_EXT extras."""
    return np.zeros((2, col.n_cells)), np.zeros(N_EXT)


@numba.njit(cache=True, inline="always")
def deposit(h, J, dh, n_cells, cells, ext, static):
    """Add the x-impulse J that the fluid gave a grain at height h (centre,
    above the bed surface) to the sums; static: it is held at rest."""
    ext[EXT_TOTAL] += J
    if h <= 0.0:
        ext[EXT_BELOW] += J
        return
    if static:
        ext[EXT_STATIC] += J
    k = int(h / dh)
    if k >= n_cells:
        ext[EXT_ABOVE] += J
        return
    cells[0, k] += J
    cells[1, k] += J * (h - k * dh) / dh


@numba.njit(cache=True)
def deposit_all(h, J, dh, n_cells, cells, ext, static):
    """``deposit`` for arrays of heights and impulses (static: one flag for all)."""
    for i in range(len(h)):
        deposit(h[i], J[i], dh, n_cells, cells, ext, static)


@numba.njit(cache=True, inline="always")
def drag_at_rest(u, tau, law):
    """The drag per unit mass on a grain at rest: u/tau (linear) or u|u|/tau."""
    if law == DRAG_LINEAR:
        return u / tau
    return u * abs(u) / tau


@dataclass(frozen=True)
class GrainStress:
    """tau_g of a window: at the nodes (K+1), its cell means (K), above the top."""
    nodes: np.ndarray
    cells: np.ndarray
    above: float


def grain_stress(col: Column, cells: np.ndarray, ext: np.ndarray, duration: float) -> GrainStress:
    """tau_g from the sums of ``deposit`` over `duration` (module notes)."""
    if duration <= 0:
        z = np.zeros(col.n_cells)
        return GrainStress(np.zeros(col.n_cells + 1), z, 0.0)
    norm = 1.0 / (col.area * duration)
    above = float(ext[EXT_ABOVE]) * norm
    # cumulative from the top: nodes[k] = above + sum_{j >= k} B_j
    tail = np.cumsum(cells[0][::-1])[::-1] * norm
    nodes = np.append(tail + above, above)
    means = nodes[1:] + cells[1] * norm
    return GrainStress(nodes, means, above)


# -- the closure ---------------------------------------------------------------
def solve(col: Column, stress: GrainStress) -> np.ndarray:
    """The table (2, K+1) of u_f(h) for the grain stress of a window (module
    notes); index K is above the grid's top."""
    K = col.n_cells
    g = np.append(stress.cells, stress.above)  # tau_g per cell, then above the top
    tab = np.zeros((2, K + 1))
    tau = col.bed_stress
    if col.profile == PROFILE_LOG:
        if tau > 0.0:
            r = 1.0 - g / tau
            c = col.u_star * np.sqrt(np.maximum(r, 0.0))
        else:
            c = np.zeros(K + 1)
        h = np.maximum(np.arange(K + 1) * col.dh, col.h0)
        L = np.log(h / col.h0) / col.kappa  # L(max(h_k, h0)), 0 at and below h0
        tab[0], tab[1] = c, _log_offsets(c, L)
        return tab
    B = g / col.mu
    tab[0], tab[1] = B, _film_offsets(B, col.u_star, col.delta, col.dh)
    return tab


@numba.njit(cache=True)
def _log_offsets(c, L):
    """o_k = sum_{j<k} (c_j+1 - c_j) L_j+1 (the log closure's sum by parts)."""
    off = np.zeros(len(c))
    for k in range(1, len(c)):
        off[k] = off[k - 1] + (c[k] - c[k - 1]) * L[k]
    return off


@numba.njit(cache=True)
def _film_offsets(B, u_star, delta, dh):
    """A_k = sum_{j<k} B_j dh, raised where u would turn negative at a node: the
    film is held at rest there and the next cell starts from 0."""
    A = np.zeros(len(B))
    for k in range(1, len(B)):
        hk = k * dh
        A[k] = A[k - 1] + B[k - 1] * dh
        u = u_star * profile_value(hk, PROFILE_PARABOLIC, 0.0, 0.0, delta) - A[k]
        if u < 0.0:
            A[k] += u
    return A


def imposed_table(col: Column) -> np.ndarray:
    """The table of the fluid without grains (tau_g = 0): the imposed profile."""
    K = col.n_cells
    return solve(col, GrainStress(np.zeros(K + 1), np.zeros(K), 0.0))


@numba.njit(cache=True, inline="always")
def column_velocity(h, profile, u_star, kappa, h0, delta, dh, n_cells, tab):
    """u_f(h) from a table of ``solve`` (numba: for the engines' drag updates)."""
    if profile == PROFILE_LOG:
        if h <= h0:
            return 0.0
        k = int(h / dh)
        if k > n_cells:
            k = n_cells
        u = tab[0, k] * (math.log(h / h0) / kappa) - tab[1, k]
        return u if u > 0.0 else 0.0
    if profile == PROFILE_PARABOLIC:
        if h <= 0.0:
            return 0.0
        he = h if h < delta else delta
        k = int(he / dh)
        if k > n_cells:
            k = n_cells
        u = u_star * profile_value(he, profile, kappa, h0, delta) \
            - (tab[1, k] + tab[0, k] * (he - k * dh))
        return u if u > 0.0 else 0.0
    return 0.0


@numba.njit(cache=True)
def _velocities(h, profile, u_star, kappa, h0, delta, dh, n_cells, tab):
    out = np.empty(len(h))
    for i in range(len(h)):
        out[i] = column_velocity(h[i], profile, u_star, kappa, h0, delta, dh, n_cells, tab)
    return out


def velocity(col: Column, tab: np.ndarray, h):
    """u_f(h) for an array (or a number) of heights."""
    h = np.asarray(h, float)
    out = _velocities(h.reshape(-1), col.profile, col.u_star, col.kappa, col.h0, col.delta,
                      col.dh, col.n_cells, tab).reshape(h.shape)
    return out if out.ndim else float(out)


def cell_of(col: Column, h: float) -> int:
    """The cell that holds height h (K above the top)."""
    return min(max(int(h / col.dh), 0), col.n_cells)


def fluid_stress_cells(col: Column, tab: np.ndarray) -> np.ndarray:
    """The fluid's own stress of a profile, cell means (K+1, the last above the
    top), from its gradient: rho_f (kappa h du/dh)^2 = tau c_k^2/u*^2 (log),
    mu du/dh = tau(h) - mu B_k (parabolic, at the cell's middle, 0 above delta;
    a cell where u is held at 0 carries that stress no less: see
    ``clamped_cells``)."""
    K = col.n_cells
    if col.profile == PROFILE_LOG:
        if col.u_star == 0.0:
            return np.zeros(K + 1)
        return col.bed_stress * (tab[0] / col.u_star) ** 2
    mid = (np.arange(K + 1) + 0.5) * col.dh
    mid[K] = col.top
    return np.where(mid < col.delta, total_stress(col, mid) - col.mu * tab[0], 0.0)


def total_stress_cells(col: Column) -> np.ndarray:
    """tau over each cell, its mean (K+1, the last at the top)."""
    K = col.n_cells
    mid = (np.arange(K + 1) + 0.5) * col.dh
    mid[K] = col.top
    return np.asarray(total_stress(col, mid), float)


def balance(col: Column, tab: np.ndarray, stress: GrainStress,
            heights=BALANCE_HEIGHTS) -> list[float]:
    """(tau_f + tau_g - tau) / tau_bed over the cells at `heights`: tau_f the
    fluid stress of the profile `tab` (``fluid_stress_cells``), tau_g the cell
    means of `stress`.  Round-off for the profile built from that stress
    where tau_f >= 0 (log); the lag between them otherwise."""
    tau_bed = col.bed_stress
    if tau_bed <= 0:
        return [math.nan] * len(heights)
    tf = fluid_stress_cells(col, tab)
    tg = np.append(stress.cells, stress.above)
    tt = total_stress_cells(col)
    out = []
    for h in heights:
        k = cell_of(col, h)
        out.append(float((tf[k] + tg[k] - tt[k]) / tau_bed))
    return out


def bed_stress_ratio(col: Column, stress: GrainStress) -> float:
    """tau_f(0)/tau(0) = 1 - tau_g(0)/tau(0), of the window's stress (signed:
    below 0 while the grains take more than the flow gives)."""
    tau = col.bed_stress
    return float(1.0 - stress.nodes[0] / tau) if tau > 0 else math.nan


def clamped_cells(col: Column, stress: GrainStress) -> int:
    """Cells where tau_f = tau - tau_g < 0 (the closure clamps there)."""
    tg = np.append(stress.cells, stress.above)
    return int(np.count_nonzero(total_stress_cells(col) - tg < 0.0))


def profile_record(col: Column, tab: np.ndarray, stress: GrainStress) -> dict:
    """The profile at the nodes, for the summary: h, u, tau_g, tau_f = tau -
    tau_g, tau, and u without grains (the imposed profile)."""
    h = col.nodes
    tau = np.asarray(total_stress(col, h), float)
    return {"h": h, "u": velocity(col, tab, h), "tau_g": stress.nodes,
            "tau_f": tau - stress.nodes, "tau": tau,
            "u_imposed": velocity(col, imposed_table(col), h)}


# -- the window and the fluid updates (both engines) -----------------------------
#: the time series columns of a run with feedback, beside bed_stress_ratio
BALANCE_COLUMNS = tuple(f"balance_{h:g}d" for h in BALANCE_HEIGHTS)
#: the arrays of an engine's fluid state (``window_arrays``); an engine keeps them
#: as attributes of one object (edmd: its State's arrays) and saves them with its state
WINDOW_ARRAYS = ("fb_tab", "fb_cells", "fb_ext", "fb_ring", "fb_ring_ext", "fb_prev",
                 "fb_info", "fb_out")


def window_arrays(col: Column, window: float, dt_fluid: float) -> dict:
    """The fluid state at the start of a run: the table in use (fb_tab, the
    imposed profile) and the one before the last update (fb_prev); the sums
    of the interval running (fb_cells, fb_ext: ``deposit``); the window of
    the last window/dt_fluid intervals' sums (fb_ring, fb_ring_ext); [intervals
    in the window, next slot] (fb_info); the balance summed since the last
    output (fb_out: one per BALANCE_HEIGHTS, then the count)."""
    K = col.n_cells
    n_w = int(round(window / dt_fluid))
    return {"fb_tab": imposed_table(col), "fb_cells": np.zeros((2, K)),
            "fb_ext": np.zeros(N_EXT), "fb_ring": np.zeros((n_w, 2, K)),
            "fb_ring_ext": np.zeros((n_w, N_EXT)), "fb_prev": imposed_table(col),
            "fb_info": np.zeros(2, np.int64), "fb_out": np.zeros(len(BALANCE_HEIGHTS) + 1)}


def window_stress(col: Column, a, interval: float) -> GrainStress:
    """tau_g over the intervals (each `interval` long) in the window of `a`."""
    count = int(a.fb_info[0])
    return grain_stress(col, a.fb_ring.sum(axis=0), a.fb_ring_ext.sum(axis=0),
                        count * interval)


def end_interval(col: Column, a, interval: float) -> GrainStress:
    """A fluid update: the interval's sums join the window (the oldest leaves),
    the balance of the interval against the profile the grains felt in it is
    added for the next output, and the profile is solved anew from tau_g over
    the window (fb_prev keeps the old one).  Returns the window's stress.  The
    engine re-measures the bed surface, where the new profile is anchored."""
    n_w = a.fb_ring.shape[0]
    slot = int(a.fb_info[1])
    a.fb_ring[slot] = a.fb_cells
    a.fb_ring_ext[slot] = a.fb_ext
    a.fb_cells[:] = 0.0
    a.fb_ext[:] = 0.0
    a.fb_info[0] = min(int(a.fb_info[0]) + 1, n_w)
    a.fb_info[1] = (slot + 1) % n_w
    this = grain_stress(col, a.fb_ring[slot], a.fb_ring_ext[slot], interval)
    a.fb_out[:-1] += balance(col, a.fb_tab, this)
    a.fb_out[-1] += 1
    stress = window_stress(col, a, interval)
    a.fb_prev[:] = a.fb_tab
    a.fb_tab[:] = solve(col, stress)
    return stress


def output_columns(col: Column, a, stress: GrainStress) -> dict:
    """The time series columns at an output: tau_f(0)/tau of the window the
    profile was solved from (`stress`), and the momentum balance (tau_f +
    tau_g - tau)/tau at BALANCE_HEIGHTS averaged over the fluid intervals
    since the last output (tau_f of the profile the grains felt, tau_g what
    they took; NaN when no interval ended since)."""
    n = a.fb_out[-1]
    row = {"bed_stress_ratio": bed_stress_ratio(col, stress)}
    for k, name in enumerate(BALANCE_COLUMNS):
        row[name] = float(a.fb_out[k] / n) if n > 0 else math.nan
    a.fb_out[:] = 0.0
    return row


def summary(scene, col: Column, a, stress: GrainStress, interval: float,
            bed_surface: float) -> dict:
    """The fluid at the end of a run: its relations (``relations``), settings,
    the profile (h, u, tau_g, tau_f, tau, u_imposed at the nodes) and the
    window it was solved from: the balance by construction (that profile
    against that window: round-off but where tau_f < 0) and lagged (the
    profile before the last update against it), the cells where tau_f < 0,
    and the shares of the drag impulse that grains at rest, above the grid's
    top and inside the bed took."""
    fl = scene.fluid
    ext = a.fb_ring_ext.sum(axis=0)
    above_bed = ext[EXT_TOTAL] - ext[EXT_BELOW]
    share = (lambda x: float(x / above_bed)) if above_bed != 0 else (lambda x: math.nan)
    return {"feedback": fl.feedback, "dt_fluid": interval, "window": fl.window,
            "window_intervals": int(a.fb_info[0]), "bed_surface": float(bed_surface),
            **relations(scene),
            "bed_stress_ratio_end": bed_stress_ratio(col, stress),
            "balance_heights": list(BALANCE_HEIGHTS),
            "balance_construction": balance(col, a.fb_tab, stress),
            "balance_lagged": balance(col, a.fb_prev, stress),
            "clamped_cells": clamped_cells(col, stress),
            "impulse_at_rest_share": share(ext[EXT_STATIC]),
            "impulse_above_grid_share": share(ext[EXT_ABOVE]),
            "impulse_in_bed_relative": share(ext[EXT_BELOW]),
            "profile_end": profile_record(col, a.fb_tab, stress)}
