"""The fluid with feedback (fluid.feedback = 'momentum', pycoupling.fluid_column):
the closure's no-grain limit to the bit and its analytic step profiles, the
grain stress from binned impulses, the momentum balance of a real edmd run
and the drag momentum it accumulated, each bad input refused with exit 2,
and runs without feedback unchanged to the bit."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pre_feedback
import pytest
from feedback_reference import drag_update_reference

from pycoupling.bed import build_bed
from pycoupling.cli import main
from pycoupling.edmd.engine import Simulation
from pycoupling.fluid import fluid_velocity
from pycoupling.fluid_column import (EXT_ABOVE, EXT_BELOW, EXT_STATIC, EXT_TOTAL, GrainStress, balance,
                                     column_for, deposit_all, grain_stress, imposed_table,
                                     new_sums, particle_density, solve, velocity)
from pycoupling.scene import load_scene

DATA = Path(__file__).parent / "data"
FEEDBACK = {"fluid.feedback": "momentum", "fluid.bed_surface": "measured"}
HEIGHTS = np.concatenate([np.linspace(-1.0, 45.0, 4001), [1 / 30, 0.05, 1.0, 19.99, 20.0, 40.0,
                                                          40.05, 1e3]])


def scene(profile: str, **over):
    name = "saltation-log" if profile == "log" else "saltation-parabolic"
    u = 0.6 if profile == "log" else 2.5
    return load_scene(name, {"box.width": 20.0, "bed.n_grains": 150, "fluid.u_star": u,
                             "grains.mass_model": "sphere", **FEEDBACK, **over})


def ulp_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Units in the last place between two arrays of doubles (>= 0 both)."""
    return np.abs(a.view(np.int64) - b.view(np.int64))


# -- the closure -------------------------------------------------------------------
@pytest.mark.parametrize("profile", ["log", "parabolic"])
def test_without_grains_the_column_is_the_imposed_profile_to_the_bit(profile):
    """tau_g = 0: both closures give today's profile_value at 4,009 heights from
    inside the bed to far above the grid's top and the film: 0 ulp apart."""
    s = scene(profile)
    col = column_for(s)
    sums, ext = new_sums(col)
    empty = grain_stress(col, sums, ext, 2.0)
    for tab in (imposed_table(col), solve(col, empty)):
        got = velocity(col, tab, HEIGHTS)
        want = fluid_velocity(HEIGHTS, s.fluid)
        assert np.max(ulp_distance(got, want)) == 0
    assert np.all(velocity(col, imposed_table(col), HEIGHTS) >= 0)


def test_log_closure_against_the_analytic_step():
    """tau_g = c below h1 = 1 d, 0 above: u = sqrt((tau - c)/rho_f)/kappa
    ln(h/h0) below h1, then u(h1) + (u*/kappa) ln(h/h1); and with c > tau
    (clamped: du/dh = 0) u = 0 below h1."""
    s = scene("log")
    col = column_for(s)
    tau, rho, kappa, h0, u = col.bed_stress, col.rho_f, col.kappa, col.h0, col.u_star
    h1 = 1.0
    h = np.linspace(0.01, 60.0, 6000)
    for cstress in (0.3 * tau, 0.9 * tau, 1.5 * tau):
        stress = step(col, cstress, h1)
        got = velocity(col, solve(col, stress), h)
        below = math.sqrt(max(tau - cstress, 0.0) / rho) / kappa
        want = np.where(h <= h0, 0.0,
                        np.where(h < h1, below * np.log(h / h0),
                                 below * math.log(h1 / h0) + u / kappa * np.log(h / h1)))
        np.testing.assert_allclose(got, want, rtol=2e-14, atol=1e-15)
        # the fluid's own stress and the grains' add up to tau, cell by cell
        assert np.max(np.abs(balance(col, solve(col, stress), stress, (0.5, 2.0, 5.0)))) \
            <= (1e-14 if cstress < tau else 0.51)


def test_parabolic_closure_against_the_analytic_step():
    """tau(h) = mu (2 u*/d)(1 - h/delta), tau_g = c below h1 = 2 d: u = u* h (2 -
    h/delta) - c h/mu below h1, u* h (2 - h/delta) - c h1/mu above, constant
    above delta; with c so large that u would turn negative it is 0 below
    h1 and starts from 0 there."""
    s = scene("parabolic")
    col = column_for(s)
    mu, u, delta, h1 = col.mu, col.u_star, col.delta, 2.0
    assert mu == pytest.approx(particle_density(s) / 18.0)  # Stokes, tau = 1 t0
    h = np.linspace(0.0, 30.0, 6001)
    u0 = u * np.minimum(h, delta) * (2.0 - np.minimum(h, delta) / delta)
    for cstress in (0.2 * col.bed_stress, 0.7 * col.bed_stress):
        got = velocity(col, solve(col, step(col, cstress, h1)), h)
        want = np.where(h < h1, u0 - cstress * h / mu, u0 - cstress * h1 / mu)
        np.testing.assert_allclose(got, np.maximum(want, 0.0), rtol=1e-13, atol=1e-12)
    big = 3.0 * col.bed_stress  # > the film's stress at every height
    got = velocity(col, solve(col, step(col, big, h1)), h)
    u_h1 = u * h1 * (2.0 - h1 / delta)
    want = np.where(h < h1, 0.0, u0 - u_h1)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-12)


def step(col, value: float, h1: float) -> GrainStress:
    """tau_g = value for h < h1 (a node), 0 above."""
    nodes = np.where(col.nodes < h1 - 1e-12, value, 0.0)
    return GrainStress(nodes, nodes[:-1].copy(), 0.0)


# -- the grains' stress --------------------------------------------------------------
def test_grain_stress_is_the_cumulative_impulse_of_the_grains_above():
    """Grains at known heights with known impulses: tau_g(h_k) = sum of the
    impulses of grains above h_k over A W at every node, its cell means the
    mean of that staircase over each cell, and the sums inside the bed, above
    the top and in all exactly as given."""
    col = column_for(scene("log"))
    h = np.array([0.31, 1.23, 2.0001, 5.51, 39.99, 50.0, -0.2, 0.3125, 0.02])  # off the nodes
    J = np.array([1.0, 2.0, -0.5, 4.0, 0.25, 5.0, 6.0, 0.125, 3.0])
    cells, ext = new_sums(col)
    deposit_all(h, J, col.dh, col.n_cells, cells, ext, False)
    W = 2.0
    st = grain_stress(col, cells, ext, W)
    norm = col.area * W
    for k, hk in enumerate(col.nodes):
        assert st.nodes[k] == pytest.approx(J[h > hk].sum() / norm, rel=1e-14, abs=1e-16)
    for k in range(col.n_cells):  # the mean over each cell, exactly
        inside = (h > col.nodes[k]) & (h <= col.nodes[k + 1])
        mean = (J[h > col.nodes[k + 1]].sum()
                + np.sum(J[inside] * (h[inside] - col.nodes[k]) / col.dh)) / norm
        assert st.cells[k] == pytest.approx(mean, rel=1e-13, abs=1e-16)
    assert ext[EXT_BELOW] == 6.0 and ext[EXT_ABOVE] == 5.0 and ext[EXT_TOTAL] == J.sum()
    assert st.above == 5.0 / norm


# -- a real run ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def feedback_run(tmp_path_factory):
    """The issue's small scene with feedback: 20 d, 150 grains, sphere masses,
    log u* = 0.6, 20 t0, through the command line."""
    out = tmp_path_factory.mktemp("fb") / "run"
    argv = ["run", "saltation-log", "--engine", "edmd", "--quiet", "--out", str(out)]
    for k, v in {"box.width": 20, "bed.n_grains": 150, "grains.mass_model": "sphere",
                 "fluid.u_star": 0.6, "run.duration": 20, **FEEDBACK}.items():
        argv += ["--set", f"{k}={v}"]
    assert main(argv) == 0
    return out


def test_a_feedback_run_balances_momentum_and_reports_it(feedback_run):
    """In the last window tau_f + tau_g = tau at three heights to round-off of
    the profile's own construction; the summary has tau_f(bed)/tau over the
    second half with its error bar, the balance residuals and the profile at
    the end; the time series has the feedback's columns."""
    summary = json.loads((feedback_run / "summary.json").read_text())
    fb = summary["fluid_feedback"]
    for r in fb["balance_construction"]:  # where the closure clamps, tau_f = 0 > tau - tau_g
        assert abs(r) < 1e-12 or (fb["clamped_cells"] > 0 and r > 0)
    assert fb["window_intervals"] == 20 and fb["density_ratio"] == 2.65
    assert fb["galileo_number"] == pytest.approx(math.sqrt(1.65) / (2.65 / 18))
    ratio, err = summary["fluid_bed_stress_ratio"], summary["fluid_bed_stress_ratio_err"]
    assert -1.0 < ratio < 1.0 and 0 < err < 1.0  # the grains take a share of the stress
    assert summary["fluid_balance"]["heights"] == [0.5, 2.0, 5.0]
    profile = fb["profile_end"]
    h, u, u0 = (np.array(profile[k]) for k in ("h", "u", "u_imposed"))
    assert len(h) == 801 and h[20] == pytest.approx(1.0)
    assert u[20] < u0[20]  # the grains slowed the fluid at 1 d
    np.testing.assert_allclose(np.array(profile["tau_f"]) + np.array(profile["tau_g"]),
                               profile["tau"], rtol=1e-12)
    series = pd.read_csv(feedback_run / "timeseries.csv")
    for col in ("bed_stress_ratio", "balance_0.5d", "balance_2d", "balance_5d"):
        assert col in series.columns
    assert series["bed_stress_ratio"].iloc[0] == 1.0  # no grain stress before the first update
    assert series["bed_surface"].nunique() > 1  # the fluid follows the bed


def test_the_grain_stress_is_the_momentum_the_drag_gave_the_grains():
    """Stepped drag update by drag update on the engine itself: the x-momentum
    the grains gained at each update, from their velocities before and after
    it (for a grain that fell asleep at it, whose velocity the sleep test then
    zeroed, the exact relaxation of its velocity), binned by their heights in
    Python, plus the drag at rest of the grains held static, is the engine's
    tau_g of the window at every node."""
    s = scene("log")
    sim = Simulation(s, build_bed(s))
    col, dt, tau = sim.column, s.edmd.dt_drag, s.fluid.tau
    mine_cells, mine_ext = new_sums(col)
    steps = sim.fluid_steps
    n_updates = 30  # 3 t0; the window of the last 2 t0 is compared
    window = []
    fell_asleep = 0
    for k in range(1, steps * n_updates + 1):
        sim.run_until(k * dt)
        fell_asleep += drag_update_reference(sim, col, dt, tau, mine_cells, mine_ext)
        if k % steps == 0:
            window.append((mine_cells.copy(), mine_ext.copy()))
            mine_cells[:], mine_ext[:] = 0.0, 0.0
            sim.fluid_update()
    last = window[-20:]
    mine = grain_stress(col, sum(w[0] for w in last), sum(w[1] for w in last), 2.0)
    engine = sim.window_stress
    assert fell_asleep > 0 and np.max(np.abs(mine.nodes)) > 0.05 * col.bed_stress
    np.testing.assert_allclose(engine.nodes, mine.nodes, rtol=1e-11, atol=1e-14 * col.bed_stress)
    ext = sim.arr.fb_ring_ext.sum(axis=0)
    for slot in (EXT_TOTAL, EXT_STATIC, EXT_BELOW):
        assert ext[slot] == pytest.approx(sum(w[1][slot] for w in last), rel=1e-11)
    assert ext[EXT_STATIC] > 0  # grains at rest above the bed took drag



def edmd_cli(sets, *args):
    """`pycoupling run saltation-log --engine edmd` with the --set values `sets`."""
    return main(["run", "saltation-log", "--engine", "edmd", "--quiet"]
                + [a for s in sets for a in ("--set", s)] + list(args))

def test_a_feedback_run_continued_is_one_long_run_to_the_bit(tmp_path):
    """The window's intervals, the profile and the sums since the last update
    are carried in the saved state: 1.05 + 0.95 t0 (continued off a fluid
    update) is the 2 t0 run, every column of the time series to the bit."""
    sets = ["box.width=10", "bed.n_grains=40", "fluid.u_star=0.6", "grains.mass_model=sphere",
            "fluid.feedback=momentum", "fluid.bed_surface=measured", "fluid.window=0.5",
            "run.output_interval=0.05"]

    def cli(*args):
        return edmd_cli(sets, *args)

    one, part = tmp_path / "one", tmp_path / "part"
    assert cli("--out", str(one), "--set", "run.duration=2") == 0
    assert cli("--out", str(part), "--bed", str(one / "bed.csv"), "--set", "run.duration=1.05") == 0
    assert cli("--continue", str(part), "--set", "run.duration=0.95") == 0
    a, b = (pd.read_csv(f / "timeseries.csv") for f in (one, part))
    cols = [k for k in a.columns if k != "wall_s"]
    pd.testing.assert_frame_equal(b[cols], a[cols], check_exact=True)
    sa, sb = (json.loads((f / "summary.json").read_text()) for f in (one, part))
    assert sb["fluid_feedback"]["profile_end"] == sa["fluid_feedback"]["profile_end"]
    assert sb["fluid_bed_stress_ratio"] == sa["fluid_bed_stress_ratio"]


def test_the_shipped_feedback_scenes_are_the_2d_scenes_with_feedback():
    """saltation-log-feedback and saltation-parabolic-feedback: the grains and
    fluid of the 2D scenes with sphere masses on the default sweep's bed, at
    u* = 0.6 and 2.5, feedback on at s = 2.65, the fluid following the bed;
    the keys' defaults leave the hash of a scene without feedback as it was."""
    for name, profile, u in (("saltation-log-feedback", "log", 0.6),
                             ("saltation-parabolic-feedback", "parabolic", 2.5)):
        s = load_scene(name)
        base = load_scene(f"saltation-{profile}")
        assert (s.fluid.profile, s.fluid.u_star, s.fluid.feedback) == (profile, u, "momentum")
        assert s.fluid.density_ratio == 2.65 and s.fluid.bed_surface == "measured"
        assert (s.width, s.bed.n_grains, s.grains.mass_model) == (40.0, 300, "sphere")
        assert s.grains.__dict__ | {"mass_model": "disk"} == base.grains.__dict__
        plain = base.replace(**{"fluid.feedback": "none", "fluid.density_ratio": 2.65})
        assert plain.digest() == base.digest() and '"feedback"' not in plain.canonical_json()
        assert s.digest() != base.replace(**{"fluid.bed_surface": "measured"}).digest()


# -- bad input ----------------------------------------------------------------------
BAD = [
    ({"fluid.density_ratio": 1}, ["fluid.density_ratio = 1.0", "(1, 1e6]"]),
    ({"fluid.density_ratio": 0.5}, ["fluid.density_ratio = 0.5"]),
    ({"fluid.dt_fluid": 0}, ["fluid.dt_fluid = 0.0", "(0, 1e3]"]),
    ({"fluid.dt_fluid": -0.1}, ["fluid.dt_fluid = -0.1"]),
    ({"fluid.window": 0.05}, ["fluid.window = 0.05", "multiple of fluid.dt_fluid"]),
    ({"fluid.window": 0.25}, ["fluid.window = 0.25", "multiple of fluid.dt_fluid"]),
    ({"fluid.profile": "none"}, ["fluid.profile = 'none'", "fluid.feedback"]),
    ({"fluid.bed_surface": "fixed"}, ["fluid.bed_surface = 'fixed'", "'measured'"]),
    ({"fluid.profile": "parabolic", "fluid.drag_law": "quadratic"},
     ["fluid.drag_law = 'quadratic'", "Stokes"]),
    ({"box.gravity": 0.0}, ["fluid.feedback = 'momentum'", "box.gravity = 0"]),
    ({"fluid.dt_fluid": 0.105, "fluid.window": 2.1},
     ["fluid.dt_fluid = 0.105", "edmd.dt_drag = 0.01"]),
    ({"fluid.grid_spacing": 0}, ["fluid.grid_spacing = 0.0"]),
]


@pytest.mark.parametrize("case", range(len(BAD) + 2))
def test_bad_feedback_input_is_one_line_and_exit_2(tmp_path, capsys, case):
    out = tmp_path / "run"
    if case < len(BAD):
        over, pieces = BAD[case]
        argv = ["run", "saltation-log", "--engine", "edmd"]
        sets = {**FEEDBACK, **over}
    elif case == len(BAD):  # a gas
        argv = ["run", "hard-disk-gas", "--engine", "edmd"]
        sets = {**FEEDBACK, "fluid.profile": "log"}
        pieces = ["fluid.feedback = 'momentum'", "bed.method = 'random'"]
    else:  # LIGGGHTS' grains are spheres: the fluid's density ratio is theirs
        argv = ["run", "saltation-log", "--engine", "liggghts"]
        sets = FEEDBACK
        pieces = ["grains.mass_model = 'disk'", "liggghts engine", "'sphere'"]
    for k, v in sets.items():
        argv += ["--set", f"{k}={v}"]
    assert main(argv + ["--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("pycoupling: bad scene")
    for piece in pieces:
        assert piece in err, (piece, err)
    assert not out.exists()  # refused before anything was written


# -- without feedback ---------------------------------------------------------------
@pytest.fixture(scope="module")
def old_code(tmp_path_factory):
    """The package of the commit before the feedback, to run on this machine
    (tests/pre_feedback.py; None where git or the commit is missing)."""
    return pre_feedback.old_package(tmp_path_factory.mktemp("pre_feedback"))


@pytest.mark.parametrize("case", ["log", "parabolic"])
def test_without_feedback_a_run_is_the_one_before_feedback_to_the_bit(tmp_path, case, old_code):
    """The final state's arrays and the time series of small runs (the cases
    of tests/data/edmd_pinned_runs.json), as the code before the feedback
    existed gives them on this machine: the same sha256, the same event
    counts, and no feedback columns."""
    pinned = json.loads((DATA / "edmd_pinned_runs.json").read_text())[case]
    (tmp_path / "new").mkdir()
    (tmp_path / "old").mkdir()
    new = pre_feedback.run_hashes(pinned["scene"], pinned["set"], tmp_path / "new")
    old = pre_feedback.old_run_hashes(old_code, case, tmp_path / "old")
    assert new["events"] == old["events"]
    assert new["state_sha256"] == old["state_sha256"]
    assert new["series_sha256"] == old["series_sha256"]
    assert "bed_stress_ratio" not in new["columns"]
    assert "fluid_feedback" not in new["summary_keys"]


def test_a_run_folder_made_before_the_feedback_is_continued_as_one_long_run(tmp_path, old_code):
    """A run folder of 2 t0 made by the code before the feedback (on this
    machine; tests/data/pre_feedback_run where git cannot give that code), its
    summary and state without the feedback's keys and fields.  Continued 1 t0
    by today's code, it is today's 3 t0 run from its bed, to the bit."""
    sets = ["box.width=10", "bed.n_grains=40", "fluid.u_star=0.5", "grains.mass_model=sphere",
            "run.output_interval=0.25"]
    old = pre_feedback.old_run_folder(old_code, tmp_path / "old", sets, 2.0)
    scene_data = json.loads((old / "summary.json").read_text())["scene"]
    assert "feedback" not in scene_data["fluid"]

    def cli(*args):
        return edmd_cli(sets, *args)

    assert cli("--continue", str(old), "--set", "run.duration=1") == 0
    assert cli("--out", str(tmp_path / "new"), "--bed", str(old / "bed.csv"),
               "--set", "run.duration=3") == 0
    a, b = (pd.read_csv(f / "timeseries.csv") for f in (tmp_path / "new", old))
    cols = [k for k in a.columns if k != "wall_s"]
    pd.testing.assert_frame_equal(b[cols], a[cols], check_exact=True)
