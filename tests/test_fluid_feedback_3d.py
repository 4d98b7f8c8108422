"""The fluid feedback in 3D (box.dimensions = 3, edmd): the column of a 3D
scene (sphere masses, bed area L x D) without grains is the imposed profile
to the bit, in the closure and through the engine's own fluid update; the
grain stress is the drag momentum the grains took, over L x D, the drag at
rest of static grains included; a short run's momentum balance closes and is
reported; a continued run is one long run to the bit; the shipped 3D
feedback scenes."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from pycoupling.bed import build_bed
from pycoupling.cli import main
from pycoupling.edmd.engine import Simulation
from pycoupling.fluid import fluid_velocity
from pycoupling.fluid_column import (EXT_STATIC, EXT_TOTAL, column_for, grain_stress,
                                     imposed_table, new_sums, solve, velocity)
from pycoupling.scene import load_scene

from feedback_reference import drag_update_reference
from test_fluid_feedback import FEEDBACK, HEIGHTS, ulp_distance

L, D = 8.0, 6.0  # a small 3D box: 150 spheres on 48 fixed ones, y_s = 3.57 d


def scene3d(profile: str, **over):
    name = "saltation-log-3d" if profile == "log" else "saltation-parabolic-3d"
    u = 0.6 if profile == "log" else 2.5
    return load_scene(name, {"box.width": L, "box.depth": D, "bed.n_grains": 150,
                             "fluid.u_star": u, **FEEDBACK, **over})


# -- without grains -----------------------------------------------------------------
@pytest.mark.parametrize("profile", ["log", "parabolic"])
def test_the_3d_column_without_grains_is_the_imposed_profile_to_the_bit(profile):
    """The column of a 3D scene: spheres (rho_p = 6/pi whatever
    grains.mass_model says), the bed area L x D; with tau_g = 0 it gives
    today's profile at 4,009 heights, 0 ulp apart."""
    s = scene3d(profile, **{"grains.mass_model": "disk"})
    col = column_for(s)
    assert col.area == L * D and col.rho_p == 6.0 / math.pi
    sums, ext = new_sums(col)
    for tab in (imposed_table(col), solve(col, grain_stress(col, sums, ext, 2.0))):
        got = velocity(col, tab, HEIGHTS)
        assert np.max(ulp_distance(got, fluid_velocity(HEIGHTS, s.fluid))) == 0


@pytest.mark.parametrize("profile", ["log", "parabolic"])
def test_the_3d_engine_without_grain_stress_keeps_the_imposed_fluid_to_the_bit(profile):
    """Through the engine: up to the first fluid update a 3D run with feedback
    is the run without it, every grain to the bit (the grains feel the
    imposed profile from the column's table); and a fluid update from a
    window that holds no impulse (its sums zeroed, as if no grain had moved or
    rested above the bed) solves the imposed table again, to the bit."""
    s = scene3d(profile)
    bed = build_bed(s)
    plain = Simulation(s.replace(**{"fluid.feedback": "none"}), bed)
    fb = Simulation(s, bed)
    t = fb.fluid_interval - s.edmd.dt_drag  # the last drag update before the first fluid one
    for sim in (plain, fb):
        sim.advance(t)
    for a, b in zip(plain.state(), fb.state()):
        assert np.array_equal(a, b)
    assert np.count_nonzero(fb.arr.fb_cells) > 0  # the grains did take drag
    imposed = imposed_table(fb.column)
    fb.advance(fb.fluid_interval)
    fb.arr.fb_cells[:] = 0.0  # as if no grain had taken any
    fb.arr.fb_ext[:] = 0.0
    fb.arr.fb_ring[:] = 0.0
    fb.arr.fb_ring_ext[:] = 0.0
    fb.fluid_update()
    assert np.array_equal(fb.arr.fb_tab, imposed)
    h = fb.state()[1] - fb.arr.fl[0]
    assert np.max(ulp_distance(velocity(fb.column, fb.arr.fb_tab, np.maximum(h, 0.0)),
                               fluid_velocity(np.maximum(h, 0.0), s.fluid))) == 0


# -- the grains' stress ----------------------------------------------------------------
def test_the_3d_grain_stress_is_the_drag_momentum_over_the_bed_area_l_times_d():
    """Stepped drag update by drag update on a 3D bed: the x-momentum that the
    drag gave the awake grains (from their velocities before and after each
    update; for a grain that fell asleep at it, the exact relaxation) and the
    drag at rest of the static grains above the bed, binned by height in
    Python and divided by L D W with the box's own numbers, is the engine's
    tau_g at every node.  At log u* = 0.45 surface grains fall asleep above
    the bed surface in these 2 t0, so the drag at rest is in the sum."""
    s = scene3d("log", **{"fluid.u_star": 0.45})
    sim = Simulation(s, build_bed(s))
    col, dt, tau = sim.column, s.edmd.dt_drag, s.fluid.tau
    cells, ext = new_sums(col)
    steps, n_updates = sim.fluid_steps, 20  # 2 t0: the window holds them all
    for k in range(1, steps * n_updates + 1):
        sim.run_until(k * dt)
        drag_update_reference(sim, col, dt, tau, cells, ext)
        if k % steps == 0:
            sim.fluid_update()
    W = n_updates * sim.fluid_interval
    above = np.cumsum(cells[0][::-1])[::-1]  # the impulse of the grains above each node
    mine = np.append(above, 0.0) / (L * D * W)
    engine = sim.window_stress
    assert int(sim.arr.fb_info[0]) == n_updates
    np.testing.assert_allclose(engine.nodes, mine, rtol=1e-11, atol=1e-14 * col.bed_stress)
    assert engine.nodes[0] > 0.2 * col.bed_stress  # the grains took a good share
    got = sim.arr.fb_ring_ext.sum(axis=0)
    assert got[EXT_TOTAL] == pytest.approx(ext[EXT_TOTAL], rel=1e-11)
    assert got[EXT_STATIC] == pytest.approx(ext[EXT_STATIC], rel=1e-11)
    assert got[EXT_STATIC] > 0.01 * got[EXT_TOTAL]  # drag at rest of grains asleep above the bed


# -- runs -------------------------------------------------------------------------------
def cli3d(profile: str, sets: dict, *args) -> int:
    name = "saltation-log-3d" if profile == "log" else "saltation-parabolic-3d"
    base = {"box.width": L, "box.depth": D, "bed.n_grains": 150,
            "fluid.u_star": 0.6 if profile == "log" else 2.5, **FEEDBACK}
    argv = ["run", name, "--engine", "edmd", "--quiet"]
    for k, v in {**base, **sets}.items():
        argv += ["--set", f"{k}={v}"]
    return main(argv + list(args))


def test_a_3d_feedback_run_balances_momentum_and_reports_it(tmp_path):
    """Log u* = 0.6, 4 t0, window 0.2 t0 (n_w = 2 intervals of 0.1 t0).

    The last profile against the window it was solved from: tau_f + tau_g =
    tau to round-off at the three heights and at every node of the profile at
    the end (the closure is exact cell by cell; 1e-12 of tau_bed is a thousand
    times the round-off of a few sums of numbers of order tau_bed).

    The lagged balance (each interval's tau_g I_n against the profile that the
    grains felt in it, solved from the window before, W_n-1 = the mean of the
    n_w intervals before n) is no identity: r_n = I_n - W_n-1 where nothing is
    clamped, and summed over N intervals the differences telescope to n_w
    boundary terms, so |mean r| <= (n_w + 1)/(2 N) (max I - min I) exactly.
    The summary's second half (rows 2 to 4 t0) holds N = 25 intervals, and the
    intervals' stress at 0.5 d stays within a range of tau_bed in this run
    (-0.07 to 0.69 tau_bed, measured): |r| <= 3/50 = 0.06.  The fluid's numbers
    are the spheres' and the box's."""
    out = tmp_path / "run"
    assert cli3d("log", {"run.duration": 4, "fluid.window": 0.2}, "--out", str(out)) == 0
    summary = json.loads((out / "summary.json").read_text())
    fb = summary["fluid_feedback"]
    assert fb["clamped_cells"] == 0
    assert max(abs(r) for r in fb["balance_construction"]) < 1e-12
    assert fb["rho_p"] == 6.0 / math.pi and fb["window_intervals"] == 2
    assert fb["bed_stress"] == pytest.approx(fb["rho_f"] * 0.36, rel=1e-14)
    profile = fb["profile_end"]
    np.testing.assert_allclose(np.array(profile["tau_f"]) + np.array(profile["tau_g"]),
                               profile["tau"], rtol=1e-12)
    u, u0 = np.array(profile["u"]), np.array(profile["u_imposed"])
    assert u[20] < 0.9 * u0[20]  # the grains slowed the fluid at 1 d
    ratio, err = summary["fluid_bed_stress_ratio"], summary["fluid_bed_stress_ratio_err"]
    assert 0.0 < ratio < 0.9 and 0 < err < 0.2
    bal = summary["fluid_balance"]
    assert bal["heights"] == [0.5, 2.0, 5.0]
    assert max(abs(r) for r in bal["residual"]) <= 3 / 50
    series = pd.read_csv(out / "timeseries.csv")
    assert series["bed_surface"].nunique() > 1  # the 3D surface is re-measured
    assert summary["mean_flux"] > 0


def test_a_3d_feedback_run_continued_is_one_long_run_to_the_bit(tmp_path):
    """Parabolic u* = 2.5: 1.05 + 0.95 t0 (continued between two fluid
    updates) is the 2 t0 run, every column of the time series to the bit,
    and the profile at the end."""
    sets = {"fluid.window": 0.5, "run.output_interval": 0.05}
    one, part = tmp_path / "one", tmp_path / "part"
    assert cli3d("parabolic", {**sets, "run.duration": 2}, "--out", str(one)) == 0
    assert cli3d("parabolic", {**sets, "run.duration": 1.05}, "--out", str(part),
                 "--bed", str(one / "bed.csv")) == 0
    assert cli3d("parabolic", {**sets, "run.duration": 0.95}, "--continue", str(part)) == 0
    a, b = (pd.read_csv(f / "timeseries.csv") for f in (one, part))
    cols = [k for k in a.columns if k != "wall_s"]
    assert "balance_0.5d" in cols
    pd.testing.assert_frame_equal(b[cols], a[cols], check_exact=True)
    sa, sb = (json.loads((f / "summary.json").read_text()) for f in (one, part))
    assert sb["fluid_feedback"]["profile_end"] == sa["fluid_feedback"]["profile_end"]
    assert sb["fluid_bed_stress_ratio"] == sa["fluid_bed_stress_ratio"]


# -- the shipped scenes ------------------------------------------------------------------
def test_the_shipped_3d_feedback_scenes_are_the_3d_scenes_with_feedback():
    """saltation-log-3d-feedback and saltation-parabolic-3d-feedback: the grains,
    box and bed of saltation-log-3d and saltation-parabolic-3d (20 x 10 d, 1,600
    spheres), at u* = 0.6 and 2.5 (sustained transport with feedback,
    docs/results.md), feedback on at s = 2.65, the fluid following the bed;
    all else as the scenes without feedback; edmd runs them."""
    from pycoupling.edmd.engine import check_scene

    for name, profile, u in (("saltation-log-3d-feedback", "log", 0.6),
                             ("saltation-parabolic-3d-feedback", "parabolic", 2.5)):
        s = load_scene(name)
        base = load_scene(f"saltation-{profile}-3d")
        assert s.is_3d and (s.width, s.depth, s.bed.n_grains) == (20.0, 10.0, 1600)
        assert (s.fluid.profile, s.fluid.u_star, s.fluid.feedback) == (profile, u, "momentum")
        assert s.fluid.density_ratio == 2.65 and s.fluid.bed_surface == "measured"
        assert (s.fluid.dt_fluid, s.fluid.window) == (0.1, 2.0)
        same = s.replace(**{"name": base.name, "fluid.u_star": base.fluid.u_star,
                            "fluid.feedback": "none", "fluid.bed_surface": "fixed"})
        assert same.canonical_json() == base.canonical_json()
        check_scene(s)  # fluid updates on drag updates
        assert column_for(s).area == 200.0
