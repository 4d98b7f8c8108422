"""LIGGGHTS through its shared library (pycoupling.liggghts.coupled): without
feedback the binary's series to the bit; the drag update that the fluid with
feedback gives the grains between chunks, against its exact relaxation and
the momentum it binned; a real coupled run's momentum balance, summary and
continuation; and each refusal before anything runs."""
from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest

from pycoupling.cli import main
from pycoupling.fluid import DRAG_LINEAR, relax_velocity
from pycoupling.fluid_column import (EXT_BELOW, EXT_STATIC, EXT_TOTAL, column_for, grain_stress,
                                     imposed_table, new_sums, velocity)
from pycoupling.liggghts.coupled import deck_parts, drag_update
from pycoupling.liggghts.launch import chunk_filter
from pycoupling.scene import load_scene

binary = pytest.mark.skipif(shutil.which("liggghts") is None,
                            reason="the liggghts binary is not installed")
SMALL = {"box.width": 20, "bed.n_grains": 150}
FEEDBACK = {"fluid.feedback": "momentum", "fluid.bed_surface": "measured",
            "grains.mass_model": "sphere"}


def cli(out, sets: dict, *args) -> int:
    """`pycoupling run saltation-log --engine liggghts` into `out` (None: no
    --out) with the --set values `sets`."""
    argv = ["run", "saltation-log", "--engine", "liggghts", "--quiet"]
    argv += ["--out", str(out)] if out is not None else []
    for k, v in sets.items():
        argv += ["--set", f"{k}={v}"]
    return main(argv + list(args))


# -- the drag update --------------------------------------------------------------
def test_the_drag_update_is_the_exact_relaxation_and_bins_its_impulse():
    """Every mobile grain's v_x is relax_velocity's (the same function as
    edmd's, bit for bit); the binned impulses sum to the momentum the mobile
    grains gained; a static grain above the bed bins m u_f/tau dt as static,
    one below the bed nothing; tau_g at the bed is then the impulse of the
    grains above it over A dt."""
    s = load_scene("saltation-log", {**SMALL, **FEEDBACK, "fluid.u_star": 0.6})
    col = column_for(s)
    tab = imposed_table(col)
    rng = np.random.default_rng(3)
    n = 60
    h = np.concatenate([rng.uniform(-2.0, 12.0, n - 2), [3.0, -1.0]])
    vx = rng.normal(0.5, 1.0, n)
    m = rng.uniform(0.7, 1.3, n)
    mobile = np.ones(n, bool)
    mobile[-2:] = False  # two static grains: above and below the bed
    vx[-2:] = 0.0
    before = vx.copy()
    cells, ext = new_sums(col)
    dt, tau = 0.01, s.fluid.tau
    drag_update(h, vx, m, mobile, dt, tau, DRAG_LINEAR, col.profile, col.u_star, col.kappa,
                col.h0, col.delta, col.dh, col.n_cells, tab, cells, ext)
    u = velocity(col, tab, h)
    for i in range(n - 2):
        assert vx[i] == relax_velocity(before[i], u[i], dt, tau, DRAG_LINEAR)
    assert vx[-2] == 0.0 and vx[-1] == 0.0  # static grains are not moved
    gained = np.sum(m[:-2] * (vx[:-2] - before[:-2]))
    at_rest = m[-2] * u[-2] / tau * dt
    assert u[-2] > 0 and ext[EXT_STATIC] == pytest.approx(at_rest, rel=1e-14)
    # every impulse is counted once (round-off of a sum of 60 terms)
    assert ext[EXT_TOTAL] == pytest.approx(gained + at_rest, rel=1e-12)
    above = h > 0
    below = np.sum((m * (vx - before))[~above & mobile])
    assert ext[EXT_BELOW] == pytest.approx(below, rel=1e-12)
    stress = grain_stress(col, cells, ext, dt)
    expected = (np.sum((m * (vx - before))[above & mobile]) + at_rest) / (col.area * dt)
    assert stress.nodes[0] == pytest.approx(expected, rel=1e-12)


def test_the_chunks_screen_lines_are_left_out_but_rows_and_errors_kept():
    keep = chunk_filter(500)
    lines = ["LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0)", "Step Atoms ke flux", "0 340 0 0",
             "run 20 pre no post no", "Step Atoms ke flux", "0 340 0 0", "20 340 1e-9 0.01",
             "Loop time of 0.0099 on 1 procs for 20 steps with 340 atoms", "",
             "500 340 1e-9 0.02", "ERROR: Lost atoms: original 340 current 339"]
    kept = [ln for ln in lines if keep(ln)]
    assert kept == ["LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0)", "Step Atoms ke flux",
                    "0 340 0 0", "500 340 1e-9 0.02",
                    "ERROR: Lost atoms: original 340 current 339"]


def test_the_deck_is_split_at_its_run_command():
    head, steps, tail = deck_parts("units si\nrun             800\nwrite_restart final.restart\n")
    assert head == ["units si"] and steps == 800 and tail == ["write_restart final.restart"]
    with pytest.raises(ValueError, match="no run command"):
        deck_parts("units si\n")


# -- real runs -----------------------------------------------------------------------
@binary
def test_without_feedback_the_library_gives_the_binarys_series_to_the_bit(tmp_path):
    """The same deck run by the binary and by the library in chunks of the
    output interval: the same numbers (flux.txt is written by LIGGGHTS)."""
    sets = {**SMALL, "fluid.u_star": 0.6, "run.duration": 3}
    assert cli(tmp_path / "binary", {**sets, "liggghts.interface": "binary"}) == 0
    assert cli(tmp_path / "library", {**sets, "liggghts.interface": "library"}) == 0
    a = (tmp_path / "binary" / "flux.txt").read_text()
    b = (tmp_path / "library" / "flux.txt").read_text()
    assert a == b and len(a.splitlines()) == 2 + 7  # header lines, outputs every 0.5 t0
    sa = json.loads((tmp_path / "binary" / "summary.json").read_text())
    sb = json.loads((tmp_path / "library" / "summary.json").read_text())
    assert (sa["interface"], sb["interface"]) == ("binary", "library")
    assert sa["mean_flux"] == sb["mean_flux"] and sb["chunk_steps"] == sb["output_steps"]


@pytest.fixture(scope="module")
def coupled_run(tmp_path_factory):
    """A coupled run with feedback, log u* = 0.6, 3 t0, then continued by 1 t0."""
    out = tmp_path_factory.mktemp("lib") / "run"
    sets = {**SMALL, **FEEDBACK, "fluid.u_star": 0.6, "run.duration": 3}
    assert cli(out, sets) == 0
    first = json.loads((out / "summary.json").read_text())
    assert cli(None, {**sets, "run.duration": 1}, "--continue", str(out)) == 0
    return out, first


@binary
def test_a_coupled_run_balances_momentum_and_reports_it_as_edmd_does(coupled_run):
    """The profile solved from the last window gives tau_f + tau_g = tau to
    round-off where tau_f >= 0; the grains took stress at the bed; the series
    and summary have edmd's feedback keys; the fluid followed the bed."""
    out, first = coupled_run
    fb = first["fluid_feedback"]
    for r in fb["balance_construction"]:
        assert abs(r) < 1e-12 or (fb["clamped_cells"] > 0 and r > 0)
    assert fb["window_intervals"] == 20 and fb["density_ratio"] == 2.65
    assert first["fluid_bed_stress_ratio"] < 0.9  # the grains took part of the stress
    profile = fb["profile_end"]
    np.testing.assert_allclose(np.array(profile["tau_f"]) + np.array(profile["tau_g"]),
                               profile["tau"], rtol=1e-12)
    h, u, u0 = (np.array(profile[k]) for k in ("h", "u", "u_imposed"))
    assert u[20] < u0[20] and h[20] == pytest.approx(1.0)  # slowed at 1 d
    assert first["interface"] == "library" and first["chunk_steps"] == 20  # 0.01 t0 of 5e-4
    series = pd.read_csv(out / "timeseries.csv")
    for name in ("bed_stress_ratio", "balance_0.5d", "balance_2d", "balance_5d", "bed_surface"):
        assert name in series.columns
    assert series["bed_stress_ratio"].iloc[0] == 1.0
    assert series["bed_surface"].nunique() > 1


@binary
def test_a_coupled_run_continues_with_its_fluid(coupled_run):
    """The continuation starts from the saved window: after 3 + 1 t0 the
    window holds 20 intervals of 0.1 t0, and its balance still closes.  Had
    the fluid state been lost, the window would hold the last 1 t0 (10)."""
    out, _ = coupled_run
    summary = json.loads((out / "summary.json").read_text())
    fb = summary["fluid_feedback"]
    assert summary["sim_time"] == pytest.approx(4.0)
    assert fb["window_intervals"] == 20
    series = pd.read_csv(out / "timeseries.csv")
    assert series["t"].iloc[-1] == pytest.approx(4.0) and len(series) == 9  # every 0.5 t0
    assert not (out / "segment-02" / "resume.restart").exists()
    assert math.isfinite(summary["fluid_bed_stress_ratio"])


BAD = [
    ({"liggghts.interface": "binary"}, "bad scene",
     ["liggghts.interface = 'binary'", "'library' or 'auto'"]),
    ({"liggghts.ranks": 2}, "bad scene", ["liggghts.ranks = 2", "1 (the shared library"]),
    ({"grains.mass_model": "disk"}, "bad scene", ["grains.mass_model = 'disk'", "'sphere'"]),
    ({"liggghts.dt_drag": 0.03}, "bad scene",
     ["fluid.dt_fluid = 0.1", "liggghts.dt_drag = 0.03"]),
    ({"liggghts.library": "/nonexistent/libliggghts.so.3"}, "missing engine",
     ["'/nonexistent/libliggghts.so.3'", "libliggghts3", "apt-get install"]),
]


@pytest.mark.parametrize("case", range(len(BAD)))
def test_what_the_library_cannot_run_is_refused_in_one_line(tmp_path, capsys, case):
    over, label, pieces = BAD[case]
    out = tmp_path / "run"
    assert cli(out, {**SMALL, **FEEDBACK, **over}) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"pycoupling: {label}: "), err
    for piece in pieces:
        assert piece in err, (piece, err)
    assert not out.exists()
