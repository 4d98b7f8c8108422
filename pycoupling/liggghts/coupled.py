"""A LIGGGHTS run through its shared library, in chunks, with the fluid of
pycoupling.fluid_column between them: the route of fluid feedback on this
engine (liggghts.interface = 'library', or 'auto' with feedback).

Run as its own process, ``python -m pycoupling.liggghts.coupled RUN_DIR``
(pycoupling.liggghts.engine starts it under the same watchdog as the binary:
a LIGGGHTS error ends the process that holds the library).  It reads
RUN_DIR/coupling.json (``write_plan``), executes the deck in.liggghts line by
line up to its ``run`` command, then runs those steps in chunks of
``run N pre no post no`` (which continue the run exactly: without feedback the
series is the binary's to the bit, a test), and ends with the deck's lines
after ``run`` (write_restart).

With fluid feedback, after every chunk of liggghts.dt_drag it does what edmd
does at a drag update (pycoupling.edmd.core.drag_and_sleep), with the same
functions of pycoupling.fluid_column: every mobile grain's v_x relaxes over the
interval towards u_f at its height (pycoupling.fluid.relax_velocity, exact at
fixed height; the deck has no drag fix then), its impulse m dv_x is binned by
height, and so is the drag at rest of every frozen grain above the bed.  Every
fluid.dt_fluid it ends a fluid interval (fluid_column.end_interval) and
re-measures the bed surface (pycoupling.bed.bed_surface_height), where the new
profile is anchored.  It writes:

- RUN_DIR/fluid.txt: the fluid's time series (t, bed_surface and
  fluid_column.output_columns) at every output step, the first at the start;
- RUN_DIR/fluid_state.npz: the fluid state at the end (fluid_column.WINDOW_ARRAYS,
  the bed surface, the step), from which a continued run goes on;
- on stdout, last, ``DONE_LINE``: the steps run, the summed loop time and the
  fluid code's time.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numba
import numpy as np

from .. import fluid_column as fc
from ..fluid_column import column_velocity, deposit, drag_at_rest
from ..bed import bed_surface_height
from ..fluid import relax_velocity
from ..scene import scene_from_dict
from .library import Liggghts, load

PLAN_FILE = "coupling.json"
FLUID_SERIES_FILE = "fluid.txt"
FLUID_STATE_FILE = "fluid_state.npz"
#: the driver's last line: the steps, chunks, LIGGGHTS' summed loop time and the
#: time of the fluid code between the chunks (drag updates, fluid updates)
DONE_LINE = ("pycoupling: ran {steps} steps in {chunks} chunks, loop time {loop:.6g} s, "
             "fluid code {fluid:.6g} s")


def write_plan(run_dir: Path, plan: dict) -> None:
    """The driver's instructions (engine side): scene (to_dict), library, deck,
    log, chunk, steps, output_steps, dt_s, width, surface, resume_fluid (a
    fluid state file or None)."""
    path = Path(run_dir) / PLAN_FILE
    path.write_text(json.dumps(plan, indent=1))


def deck_parts(text: str) -> tuple[list[str], int, list[str]]:
    """(lines before the deck's run command, its steps, lines after it)."""
    lines = text.splitlines()
    for k, line in enumerate(lines):
        words = line.split()
        if words and words[0] == "run":
            return lines[:k], int(words[1]), lines[k + 1:]
    raise ValueError("the deck has no run command")


@numba.njit(cache=True)
def drag_update(h, vx, m, mobile, dt, tau, law, profile, u_star, kappa, h0, delta, dh,
                n_cells, tab, cells, ext):
    """edmd's drag update (pycoupling.edmd.core.drag_and_sleep) on arrays: v_x
    of every mobile grain relaxed over dt towards u_f(h) (vx changed in place),
    its impulse binned; the drag at rest over dt of every other grain above
    the bed binned as static.  Scene units."""
    for i in range(len(h)):
        u = column_velocity(h[i], profile, u_star, kappa, h0, delta, dh, n_cells, tab)
        if mobile[i]:
            vnew = relax_velocity(vx[i], u, dt, tau, law)
            deposit(h[i], m[i] * (vnew - vx[i]), dh, n_cells, cells, ext, False)
            vx[i] = vnew
        elif h[i] > 0.0 and u != 0.0:
            deposit(h[i], m[i] * drag_at_rest(u, tau, law) * dt, dh, n_cells, cells, ext, True)


@numba.njit(cache=True)
def drag_update_si(x, v, length, speed, surface, m, mobile, dt, tau, law, profile, u_star,
                   kappa, h0, delta, dh, n_cells, tab, cells, ext):
    """``drag_update`` on LIGGGHTS' arrays (natoms, 3) in SI units: heights
    from x's z (the scene's y), v's x component changed in place."""
    n = x.shape[0]
    h = np.empty(n)
    vx = np.empty(n)
    for i in range(n):
        h[i] = x[i, 2] / length - surface
        vx[i] = v[i, 0] / speed
    drag_update(h, vx, m, mobile, dt, tau, law, profile, u_star, kappa, h0, delta, dh,
                n_cells, tab, cells, ext)
    for i in range(n):
        if mobile[i]:
            v[i, 0] = vx[i] * speed


class Fluid:
    """The fluid side of a coupled run: the column, its state, the grains'
    fixed numbers (by atom ID), and the series rows."""

    def __init__(self, scene, plan: dict, lmp: Liggghts, units):
        self.scene, self.units = scene, units
        self.col = fc.column_for(scene, plan["width"])
        self.width = float(plan["width"])
        self.depth = scene.depth if scene.is_3d else None
        fl = scene.fluid
        self.dt = scene.liggghts.dt_drag
        self.interval = fl.dt_fluid
        self.fluid_chunks = int(round(fl.dt_fluid / self.dt))
        self.tau, self.law = fl.tau, fc.drag_law_code(fl)
        self.mobile = lmp.gather_int("type") == 1
        self.mass = lmp.gather("rmass", 1)[:, 0] / units.mass_kg
        self.diameter = 2.0 * lmp.gather("radius", 1)[:, 0] / units.length_m
        if plan.get("resume_fluid"):
            with np.load(plan["resume_fluid"]) as data:
                arrays = {k: data[k].copy() for k in fc.WINDOW_ARRAYS}
                self.surface = float(data["bed_surface"])
                self.start_step = int(data["step"])
        else:
            arrays = fc.window_arrays(self.col, fl.window, fl.dt_fluid)
            self.surface = float(plan["surface"])
            self.start_step = 0
        self.a = SimpleNamespace(**arrays)
        self.stress = fc.window_stress(self.col, self.a, self.interval)
        self.rows = []

    def drag(self, lmp: Liggghts) -> None:
        """The drag update after a chunk: v_x of the mobile grains."""
        x = lmp.gather("x", 3)
        v = lmp.gather("v", 3)
        self.y = x[:, 2] / self.units.length_m  # for a fluid update right after
        c, a = self.col, self.a
        drag_update_si(x, v, self.units.length_m, self.units.velocity_m_s, self.surface,
                       self.mass, self.mobile, self.dt, self.tau, self.law, c.profile,
                       c.u_star, c.kappa, c.h0, c.delta, c.dh, c.n_cells, a.fb_tab, a.fb_cells,
                       a.fb_ext)
        lmp.scatter("v", v)

    def update(self) -> None:
        """A fluid update, right after a drag update: the window moves on, the
        profile is solved anew and anchored at the bed surface measured now
        (from the heights the drag update read: no step ran since)."""
        self.stress = fc.end_interval(self.col, self.a, self.interval)
        self.surface = bed_surface_height(self.y, self.diameter, self.width, depth=self.depth)

    def record(self, t: float) -> None:
        self.rows.append({"t": t, "bed_surface": self.surface}
                         | fc.output_columns(self.col, self.a, self.stress))

    def write(self, run_dir: Path, step: int) -> None:
        names = list(self.rows[0])
        lines = [" ".join(names)] + [" ".join(repr(float(r[k])) for k in names)
                                     for r in self.rows]
        (run_dir / FLUID_SERIES_FILE).write_text("\n".join(lines) + "\n")
        tmp = run_dir / f".{FLUID_STATE_FILE}.tmp"
        with open(tmp, "wb") as f:
            np.savez(f, bed_surface=self.surface, step=step, **vars(self.a))
        os.replace(tmp, run_dir / FLUID_STATE_FILE)


def main(run_dir: str) -> int:
    run_dir = Path(run_dir)
    plan = json.loads((run_dir / PLAN_FILE).read_text())
    scene = scene_from_dict(plan["scene"])
    head, steps, tail = deck_parts((run_dir / plan["deck"]).read_text())
    lib = load(plan["library"])
    os.chdir(run_dir)
    lmp = Liggghts(lib, ["-log", plan["log"]])
    for line in head:
        lmp.command(line)
    feedback = scene.fluid.feedback != "none"
    fluid = None
    if feedback:
        from .units import scene_units
        units = scene_units(scene)
        fluid = Fluid(scene, plan, lmp, units)
        t0_steps = units.time_s / plan["dt_s"]
    chunk, out_steps = int(plan["chunk"]), int(plan["output_steps"])
    if steps % chunk or out_steps % chunk:
        raise ValueError(f"chunk {chunk} divides neither the run's {steps} steps nor the "
                         f"output interval's {out_steps}")
    lmp.command("run 0")  # set up once; every chunk then continues with pre no
    # the chunks' screen lines are many: the log keeps the set-up and the end only
    lmp.command("log none")
    step = fluid.start_step if feedback else 0
    if feedback:
        fluid.record(step / t0_steps)
    loop = fluid_wall = 0.0
    n_chunks = steps // chunk
    for k in range(1, n_chunks + 1):
        start = time.perf_counter()
        lmp.command(f"run {chunk} pre no post no")
        loop += time.perf_counter() - start
        step += chunk
        if feedback:
            start = time.perf_counter()
            fluid.drag(lmp)
            if k % fluid.fluid_chunks == 0:
                fluid.update()
            if (k * chunk) % out_steps == 0:
                fluid.record(step / t0_steps)
            fluid_wall += time.perf_counter() - start
    lmp.command(f"log {plan['log']} append")
    for line in tail:
        lmp.command(line)
    if feedback:
        fluid.write(run_dir, step)
    lmp.close()
    print(DONE_LINE.format(steps=steps, chunks=n_chunks, loop=loop, fluid=fluid_wall), flush=True)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1]))
    except Exception as exc:  # one line the watchdog reads as the run's error
        print(f"ERROR: pycoupling.liggghts.coupled: {type(exc).__name__}: {exc}", flush=True)
        sys.exit(1)
