"""The event-driven hard-disk engine: Python orchestration of the numba core.

``Simulation`` holds the state of one scene (pycoupling.edmd.core) and
advances it; ``run`` is the engine entry point used by pycoupling.runner.

Order of a run: build the state from the bed (velocities drawn for a gas),
predict every grain's first event, then repeat until run.duration: process
events up to the next global time (a drag update every edmd.dt_drag, an
output every run.output_interval, a snapshot every run.snapshot_interval);
at a drag time update the velocities and test for sleep; at an output time
measure, check for overlaps and lost grains, and re-measure the bed surface
if asked.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numba
import numpy as np
import pandas as pd

from ..bed import Bed, bed_surface_height
from ..errors import EngineError, InelasticCollapseError, OverlapError
from ..fluid import drag_law_code
from ..scene import Scene
from ..snapshots import Snapshot, write_snapshot
from . import core as c
from .kernels import INF
from .queue import heap_build

GRID_MARGIN = 40.0  # d of cells above the initial bed; higher grains share the open top row
# A deposited bed has exact contacts at rest: hard grains falling from there collide
# at vanishing speeds, ever faster (a degenerate collapse, even with the TC model).
# All heights are stretched by this factor about the lowest grain, which opens every
# supporting contact by about 1e-3 d and never closes a gap (all |dy| grow).
BED_LIFT = 1e-3
EVENT_CHUNK = 1 << 21  # events between two looks at the wall clock


class Simulation:
    """The state of one scene in the event-driven engine.

    log_events: keep the first log_events collision events (time, i, j,
    kind) in ``event_log`` (tests compare them with the naive reference).
    velocities: (vx, vy) to start from; without them a gas gets a Maxwell
    distribution and a bed starts at rest, its contacts opened by BED_LIFT.
    y_surface: the bed surface height, instead of measuring it from the bed.
    """

    def __init__(self, scene: Scene, bed: Bed, log_events: int = 0,
                 velocities: tuple[np.ndarray, np.ndarray] | None = None,
                 y_surface: float | None = None):
        self.scene = scene
        n = bed.n
        g = scene.grains
        F = np.zeros((n, c.NF))
        S = np.zeros((n, c.NS), np.int64)
        a = 0.5 * bed.diameter
        mass = bed.diameter ** g.mass_exponent
        F[:, c.X] = np.mod(bed.x, bed.width)
        at_rest = velocities is None and not scene.is_gas
        if at_rest:
            F[:, c.Y] = bed.y.min() + (bed.y - bed.y.min()) * (1.0 + BED_LIFT)
        else:
            F[:, c.Y] = bed.y
        F[:, c.A] = a
        F[:, c.M] = mass
        F[:, c.INVM] = np.where(bed.fixed, 0.0, 1.0 / mass)
        F[:, c.TLAST] = -1e300
        F[:, c.TSTATIC] = -1e300
        S[:, c.FIXED] = bed.fixed
        mobile = ~bed.fixed
        if velocities is not None:
            F[:, c.VX], F[:, c.VY] = velocities
        elif scene.is_gas and scene.edmd.temperature > 0:
            F[:, c.VX], F[:, c.VY] = _maxwell(mass, mobile, scene.edmd.temperature, scene.run.seed)
        F[bed.fixed, c.VX] = 0.0
        F[bed.fixed, c.VY] = 0.0
        self.F, self.S = F, S
        self.mobile = mobile
        self.width = bed.width
        if y_surface is None:
            y_surface = 0.0 if scene.is_gas else bed_surface_height(bed.y, bed.diameter, bed.width)
        self.y_surface = y_surface

        L = bed.width
        cell = 2.0 * float(a.max()) * (1.0 + 1e-9)
        ncx = int(L // cell)
        if ncx < 3:
            raise EngineError(f"box.width = {L} is too narrow for the cell list: "
                              f"at least 3 cells of {cell:.3g} d (the largest diameter) are needed")
        periodic = scene.box.periodic_y
        if periodic:
            H = scene.height
            ymin = 0.0
            ncy = int(H // cell)
            if ncy < 3:
                raise EngineError(f"box height {H} is too small: at least 3 cells of {cell:.3g} d")
            csy = H / ncy
            F[:, c.Y] = np.mod(F[:, c.Y], H)
        else:
            H = scene.height
            ymin = float(bed.y.min() - a.max())
            top = float(bed.y.max()) + GRID_MARGIN
            if scene.box.lid is not None:
                top = min(top, scene.box.lid)
            ncy = max(1, int((top - ymin) // cell))
            csy = (top - ymin) / ncy
        P = np.zeros(c.NP)
        IP = np.zeros(c.NIP, np.int64)
        e, fl = scene.edmd, scene.fluid
        P[c.P_L] = L
        P[c.P_H] = H if math.isfinite(H) else 0.0
        P[c.P_G] = scene.box.gravity
        P[c.P_R] = g.restitution
        P[c.P_MU] = g.friction
        P[c.P_BETA0] = g.beta0
        P[c.P_Q] = g.inertia_factor
        P[c.P_TC] = e.tc
        P[c.P_YMIN] = ymin
        P[c.P_CSX] = L / ncx
        P[c.P_CSY] = csy
        P[c.P_COLLAPSE] = e.collapse_interval
        P[c.P_VSLEEP] = e.sleep_velocity
        P[c.P_TSLEEP] = e.sleep_time
        P[c.P_LID] = scene.box.lid if scene.box.lid is not None else 0.0
        P[c.P_USTAR] = fl.u_star
        P[c.P_KAPPA] = fl.kappa
        P[c.P_H0] = fl.h0
        P[c.P_DELTA] = fl.delta
        P[c.P_TAU] = fl.tau
        P[c.P_YS] = self.y_surface
        P[c.P_OVERLAP_TOL] = 1e-8
        IP[c.IP_NCX] = ncx
        IP[c.IP_NCY] = ncy
        IP[c.IP_PERIODIC_Y] = int(periodic)
        IP[c.IP_LID] = int(scene.box.lid is not None and not periodic)
        IP[c.IP_SLEEP] = int(e.sleep)
        IP[c.IP_LOG] = int(log_events > 0)
        IP[c.IP_PROFILE] = fl.profile_code
        IP[c.IP_DRAG_LAW] = drag_law_code(fl)
        self.P, self.IP = P, IP
        self.head = -np.ones(ncx * ncy, np.int64)
        for i in range(n):
            cx, cy = c.cell_of(F[i, c.X], F[i, c.Y], P, IP)
            c.cell_insert(S, self.head, ncx, i, cx, cy)
        self.EVT = np.full(n, INF)
        self.EVK = np.zeros(n, np.int64)
        self.EVP = -np.ones(n, np.int64)
        self.EVC = np.zeros(n, np.int64)
        self.heap = np.arange(n, dtype=np.int64)
        self.hpos = np.arange(n, dtype=np.int64)
        heap_build(self.EVT, self.heap, self.hpos)
        self.CNT = np.zeros(c.NC, np.int64)
        self.ACC = np.zeros(1)
        self.LOG = np.zeros((max(log_events, 1), 4))
        self.time = 0.0
        if e.sleep and at_rest:
            # the deposited bed is at rest, each grain held by two others: the grains
            # that the fluid cannot push start asleep
            from ..fluid import fluid_velocity
            u = fluid_velocity(F[:, c.Y] - self.y_surface, fl)
            asleep = mobile & (np.abs(u) <= e.sleep_velocity)
            S[asleep, c.ASLEEP] = 1
            F[asleep, c.INVM] = 0.0
        _predict_all(F, S, P, IP, self.EVT, self.EVK, self.EVP, self.EVC, self.heap,
                     self.hpos, self.head, 0.0)

    # -- advancing ------------------------------------------------------------
    def run_until(self, t_stop: float, max_events: int = 2 ** 62) -> int:
        """Process events up to time t_stop; raise on collapse or overlap."""
        n = c.run_until(self.F, self.S, self.P, self.IP, self.EVT, self.EVK, self.EVP,
                        self.EVC, self.heap, self.hpos, self.head, self.CNT, self.ACC,
                        self.LOG, t_stop, max_events)
        status = self.CNT[c.C_STATUS]
        if status != c.ST_OK:
            self._raise(status)
        if n < max_events:
            self.time = t_stop
        return n

    def drag_and_sleep(self, dt: float, apply_drag: bool) -> None:
        c.drag_and_sleep(self.F, self.S, self.P, self.IP, self.EVT, self.EVK, self.EVP,
                         self.EVC, self.heap, self.hpos, self.head, self.CNT, self.time, dt,
                         apply_drag)

    def _raise(self, status: int) -> None:
        i, j = int(self.CNT[c.C_BAD_I]), int(self.CNT[c.C_BAD_J])
        t = float(self.EVT[i]) if math.isfinite(self.EVT[i]) else self.time
        if status == c.ST_COLLAPSE:
            raise InelasticCollapseError(
                f"inelastic collapse at t = {t:.6g} t0: grains {i} and {j} collided inelastically "
                f"less than edmd.collapse_interval = {self.scene.edmd.collapse_interval:g} t0 "
                f"after a previous collision; switch on the TC model (edmd.tc > "
                f"collapse_interval, e.g. 1e-4)")
        if status == c.ST_STALL:
            raise InelasticCollapseError(
                f"the clock stalled at t = {t:.6g} t0: grain {i} had {c.STALL_COLLISIONS} "
                f"collisions in a row, each within edmd.collapse_interval = "
                f"{self.scene.edmd.collapse_interval:g} t0 of the last (last partner {j}); "
                f"a larger edmd.tc or sleeping grains (edmd.sleep) may help")
        raise OverlapError(f"grains {i} and {j} overlap at t = {t:.6g} t0 "
                           "(a numerical failure of the event-driven engine)")

    # -- measuring --------------------------------------------------------------
    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, vx, vy) of every grain at the current time."""
        return _state_at(self.F, self.S, self.time, self.P[c.P_G])

    def measure(self) -> dict:
        x, y, vx, vy = self.state()
        F, mob = self.F, self.mobile
        m = F[:, c.M]
        a = F[:, c.A]
        q = self.scene.grains.inertia_factor
        return {"t": self.time,
                "flux": float(np.sum(m[mob] * vx[mob]) / self.width),
                "kinetic_energy": float(0.5 * np.sum(m[mob] * (vx[mob] ** 2 + vy[mob] ** 2))),
                "rotational_energy": float(0.5 * np.sum(q * m[mob] * a[mob] ** 2
                                                        * F[mob, c.W] ** 2)),
                "pair_collisions": int(self.CNT[c.C_PAIR]),
                "static_collisions": int(self.CNT[c.C_STATIC]),
                "asleep": int(np.count_nonzero(self.S[:, c.ASLEEP])),
                "virial": float(self.ACC[c.ACC_VIRIAL]),
                "bed_surface": float(self.P[c.P_YS])}

    def check(self) -> None:
        """Overlaps beyond 1e-6 d and grains lost below the bottom are errors."""
        count, i, j, worst = c.find_overlaps(self.F, self.S, self.P, self.IP, self.head, 1e-6,
                                               self.time)
        if count:
            raise OverlapError(f"{count} pairs of grains overlap at t = {self.time:.6g} t0, "
                               f"the worst ({i}, {j}) by {worst:.3g} d")
        if not self.scene.box.periodic_y and np.any(~self.mobile):
            x, y, vx, vy = self.state()
            low = float(self.F[~self.mobile, c.Y].min()) - 2.0
            lost = np.nonzero(self.mobile & (y < low))[0]
            if len(lost):
                raise EngineError(f"{len(lost)} grains fell through the bottom by t = "
                                  f"{self.time:.6g} t0 (grain {lost[0]} at y = {y[lost[0]]:.3g})")

    def remeasure_bed_surface(self) -> None:
        x, y, vx, vy = self.state()
        self.P[c.P_YS] = bed_surface_height(y, 2 * self.F[:, c.A], self.width)

    def snapshot(self) -> Snapshot:
        x, y, vx, vy = self.state()
        return Snapshot(self.time, x, y, vx, vy, self.F[:, c.W].copy(), 2 * self.F[:, c.A],
                        ~self.mobile, self.S[:, c.ASLEEP] != 0)

    @property
    def event_log(self) -> np.ndarray:
        return self.LOG[: self.CNT[c.C_LOGN]].copy()

    @property
    def events(self) -> dict:
        C = self.CNT
        return {"pair": int(C[c.C_PAIR]), "fixed": int(C[c.C_STATIC]), "cell": int(C[c.C_CELL]),
                "lid": int(C[c.C_LIDHIT]), "stale": int(C[c.C_STALE]),
                "tc_elastic": int(C[c.C_TC]), "wake": int(C[c.C_WAKE]),
                "sleep": int(C[c.C_SLEEP]), "drag_updates": int(C[c.C_DRAG])}


@numba.njit(cache=True)
def _predict_all(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, now):
    for i in range(F.shape[0]):
        if not c.is_static(S, i):
            c.predict(F, S, P, IP, EVT, EVK, EVP, EVC, heap, hpos, head, i, now, False)


@numba.njit(cache=True)
def _state_at(F, S, t, g):
    n = F.shape[0]
    x = np.empty(n)
    y = np.empty(n)
    vx = np.empty(n)
    vy = np.empty(n)
    for i in range(n):
        x[i], y[i], vx[i], vy[i] = c.pos_at(F, S, i, t, g)
    return x, y, vx, vy


def _maxwell(mass, mobile, kT, seed):
    """Velocities of a 2D gas at temperature kT with zero total momentum."""
    rng = np.random.default_rng(seed)
    n = len(mass)
    v = rng.normal(size=(n, 2)) * np.sqrt(kT / mass)[:, None]
    v[~mobile] = 0.0
    m = mass[mobile]
    v[mobile] -= (m[:, None] * v[mobile]).sum(0) / m.sum()
    e = 0.5 * np.sum(m[:, None] * v[mobile] ** 2)
    v[mobile] *= math.sqrt(kT * np.count_nonzero(mobile) / e)  # exactly E = N kT in 2D
    return v[:, 0].copy(), v[:, 1].copy()


def run(scene: Scene, bed: Bed, out: Path, progress: bool = False) -> tuple[pd.DataFrame, dict]:
    """Run a scene from its bed; returns the time series and summary fields."""
    from tqdm import tqdm

    run_, e = scene.run, scene.edmd
    sim = Simulation(scene, bed)
    sim.check()
    drag_on = scene.fluid.profile != "none"
    every_dt = drag_on or e.sleep
    duration = run_.duration
    rows = [sim.measure() | {"wall_s": 0.0}]
    k_drag, k_out, k_snap = 1, 1, 0
    snap_on = run_.snapshot_interval > 0
    if snap_on:
        write_snapshot(out / "snapshots", 0, sim.snapshot())
        k_snap = 1
    start = time.perf_counter()
    bar = tqdm(total=duration, unit="t0", disable=not progress, leave=False,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} t0 [{elapsed}<{remaining}]")
    while sim.time < duration:
        times = [duration, k_out * run_.output_interval]
        if every_dt:
            times.append(k_drag * e.dt_drag)
        if snap_on:
            times.append(k_snap * run_.snapshot_interval)
        t_next = min(times)
        try:
            # in chunks of events, so that the wall-clock limit holds even when the
            # simulated clock crawls
            while sim.run_until(t_next, max_events=EVENT_CHUNK) == EVENT_CHUNK:
                if time.perf_counter() - start > run_.wall_time_limit:
                    raise EngineError(f"wall-clock limit run.wall_time_limit = "
                                      f"{run_.wall_time_limit:g} s reached at t = "
                                      f"{sim.time:.4g} t0 (simulated time crawls)", out)
        except EngineError as exc:
            raise type(exc)(exc.reason, out) from None
        if every_dt and t_next == k_drag * e.dt_drag:
            sim.drag_and_sleep(e.dt_drag, drag_on)
            k_drag += 1
        if snap_on and t_next == k_snap * run_.snapshot_interval:
            write_snapshot(out / "snapshots", k_snap, sim.snapshot())
            k_snap += 1
        if t_next == k_out * run_.output_interval or t_next == duration:
            if t_next == k_out * run_.output_interval:
                k_out += 1
            try:
                sim.check()
            except EngineError as exc:
                raise type(exc)(exc.reason, out) from None
            if scene.fluid.bed_surface == "measured" and not scene.is_gas:
                sim.remeasure_bed_surface()
            rows.append(sim.measure() | {"wall_s": time.perf_counter() - start})
            bar.update(sim.time - bar.n)
            if time.perf_counter() - start > run_.wall_time_limit:
                raise EngineError(f"wall-clock limit run.wall_time_limit = "
                                  f"{run_.wall_time_limit:g} s reached at t = {sim.time:.4g} t0", out)
    bar.close()
    wall = time.perf_counter() - start
    frame = pd.DataFrame(rows).drop_duplicates("t", keep="last")
    collisions = (frame["pair_collisions"] + frame["static_collisions"]).to_numpy()
    frame.insert(4, "collisions", np.diff(collisions, prepend=0))
    events = sim.events
    n_coll = events["pair"] + events["fixed"]
    extra = {"sim_time": sim.time, "events": events, "events_per_second": n_coll / wall,
             "all_events_per_second": sum(events.values()) / wall,
             "engine_wall_time_s": wall, "bed_surface_height": sim.y_surface}
    if scene.is_gas:
        extra.update(_gas_summary(scene, sim, frame))
    return frame, extra


def _gas_summary(scene: Scene, sim: Simulation, frame: pd.DataFrame) -> dict:
    """Equation of state from the collision virial over the second half:
    P A = N k T + (1 / (2 dt)) sum_collisions sigma P_n   (2D hard disks)."""
    from analysis.stats import blocking_error

    n = int(np.count_nonzero(sim.mobile))
    half = frame[frame["t"] >= 0.5 * frame["t"].iloc[-1]]
    kT_series = half["kinetic_energy"].to_numpy() / n  # 2D: E = N k T
    dt = np.diff(half["t"].to_numpy())
    dvir = np.diff(half["virial"].to_numpy())
    kT_mid = 0.5 * (kT_series[1:] + kT_series[:-1])
    z = 1.0 + dvir / (2.0 * dt * n * kT_mid)
    z_mean, z_err, _ = blocking_error(z)
    area = sim.width * scene.height
    phi = float(np.sum(np.pi * sim.F[sim.mobile, c.A] ** 2) / area)
    pairs = sim.CNT[c.C_PAIR]
    return {"area_fraction": phi, "kinetic_temperature": float(np.mean(kT_series)),
            "kinetic_temperature_definition": "k T = E_translational / N (2 degrees of freedom)",
            "compressibility_Z": z_mean, "compressibility_Z_err": z_err,
            "collisions_per_grain_per_time": float(2.0 * pairs / (n * sim.time))}
