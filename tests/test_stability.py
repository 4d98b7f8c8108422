"""Outcome classification of a run (analysis.stability) on synthetic
summaries, the overlap measure on exact small cases, and one tiny real
stability map through the sweep on both engines."""
import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from analysis.stability import (CATEGORIES, classify_outcome, failure_category, flux_differs,
                                max_overlap)


def failed(reason, error_type="EngineError"):
    return {"status": "failed", "error_type": error_type, "reason": reason}


@pytest.mark.parametrize("summary, category", [
    (failed("inelastic collapse at t = 0.05 t0: grains 3 and 4 ...", "InelasticCollapseError"),
     "collapse"),
    (failed("the clock stalled at t = 1 t0: ...", "StallError"), "stall"),
    (failed("grains 1 and 2 overlap at t = 1 t0", "OverlapError"), "overlap"),
    (failed("time step too large: dt = 5e-05 s is 0.875 of the shortest expected contact",
            "RefusedError"), "refused"),
    (failed("grains were lost: 300 of 340 left at step 1000", "LostGrainsError"), "lost"),
    (failed("3 grains fell through the bottom by t = 2 t0", "LostGrainsError"), "lost"),
    (failed("kinetic energy blew up: 1e3 J per mobile grain > 1 J at step 5", "BlowUpError"),
     "blowup"),
    (failed("wall-clock limit of 60 s reached", "WallClockError"), "timeout"),
    (failed("LIGGGHTS exited with code 1"), "failed"),
    # the sweep's own record of a worker that died: its exception's class name
    (failed("KilledWorker: attempted to run task run-abc on 3 different workers",
            "KilledWorker"), "failed"),
    # by type, never by text: an untyped error that reads like a collapse is 'failed'
    (failed("inelastic collapse at t = 0.05 t0; time step too large; wall-clock limit"),
     "failed"),
    ({"status": "failed", "reason": "InelasticCollapseError: inelastic collapse at ..."},
     "failed"),
])
def test_failed_runs_by_error_type(summary, category):
    assert failure_category(summary) == category
    out = classify_outcome(summary)
    assert out["category"] == category and out["category"] in CATEGORIES
    assert out["detail"] == summary["reason"][:200]


def test_every_engine_error_class_has_a_category():
    """Every subclass of EngineError maps to its own category (errors.py is the list)."""
    import pycoupling.errors as errors
    from analysis.stability import CATEGORY_TEXT, ERROR_CATEGORY

    kinds = {name for name, obj in vars(errors).items() if isinstance(obj, type)
             and issubclass(obj, errors.EngineError) and obj is not errors.EngineError}
    assert kinds == set(ERROR_CATEGORY)
    assert len(set(ERROR_CATEGORY.values())) == len(ERROR_CATEGORY)
    assert set(ERROR_CATEGORY.values()) <= set(CATEGORIES) == set(CATEGORY_TEXT)


def test_missing_and_running_runs():
    assert classify_outcome(None)["category"] == "missing"
    assert classify_outcome({"status": "running"})["category"] == "missing"


def test_wrong_flux_needs_three_error_bars_and_ten_percent():
    ok = {"status": "ok"}
    # 20 % off, 10 sigma of the difference: wrong
    assert classify_outcome(ok, 1.2, 0.01, 1.0, 0.01)["category"] == "wrong_flux"
    # 20 % off but only 1.4 sigma (errors 0.1 each): within the noise
    assert classify_outcome(ok, 1.2, 0.1, 1.0, 0.1)["category"] == "ok"
    # 5 % off at 35 sigma: significant but below 10 %: ok
    assert classify_outcome(ok, 1.05, 0.001, 1.0, 0.001)["category"] == "ok"
    # no reference: not judged
    out = classify_outcome(ok, 5.0, 0.01)
    assert out["category"] == "ok" and "not judged" in out["detail"]
    assert flux_differs(1.0, math.nan, 1.0, 0.1) is None
    # just inside and just outside 3 sigma (0.424 here, above 10 %)
    assert flux_differs(1.0 + 2.99 * math.hypot(0.1, 0.1), 0.1, 1.0, 0.1) is False
    assert flux_differs(1.0 + 3.01 * math.hypot(0.1, 0.1), 0.1, 1.0, 0.1) is True


def test_large_overlap_of_a_finished_run():
    ok = {"status": "ok"}
    assert classify_outcome(ok, 1.0, 0.1, 1.0, 0.1, max_overlap=0.2)["category"] == "overlap"
    assert classify_outcome(ok, 1.0, 0.1, 1.0, 0.1, max_overlap=0.01)["category"] == "ok"


def test_max_overlap_exact_cases():
    d = np.ones(2)
    assert max_overlap([0.0, 0.9], [0.0, 0.0], d, 10.0) == pytest.approx(0.1)
    assert max_overlap([0.0, 1.5], [0.0, 0.0], d, 10.0) == 0.0  # apart: none
    # across the periodic boundary: x = 0.2 and 9.9 are 0.3 apart
    assert max_overlap([0.2, 9.9], [0.0, 0.0], d, 10.0) == pytest.approx(0.7)
    # unequal disks: radii 0.5 and 1, centres 1.2 apart: overlap 0.3 of the mean 1.5
    assert max_overlap([0.0, 0.0], [0.0, 1.2], [1.0, 2.0], 10.0) == pytest.approx(0.2)
    # two fixed grains overlapping do not count
    assert max_overlap([0.0, 0.5, 5.0], [0.0, 0.0, 0.0], np.ones(3), 10.0,
                       fixed=[True, True, False]) == 0.0


TINY_MAP = """
name = "tinymap"
engines = ["edmd", "liggghts"]
[set]
box.width = 10.0
bed.n_grains = 40
run.duration = 2.0
run.output_interval = 0.05
grains.mass_model = "sphere"
[profile.log]
scene = "saltation-log"
u_star = [0.2]
[study.accuracy]
profile = "log"
u_star = 0.3
[study.accuracy.edmd]
reference = { "edmd.dt_drag" = 0.005 }
vary = { "edmd.dt_drag" = [0.05] }
[study.accuracy.liggghts]
reference = { "liggghts.timestep_fraction" = 0.02 }
vary = { "liggghts.timestep_fraction" = [0.05] }
[study.stability]
profile = "log"
u_star = 0.3
[study.stability.edmd]
x = { "edmd.tc" = [0.0, 1e-4] }
y = { "grains.restitution" = [0.3] }
reference = { "edmd.tc" = 1e-4 }
[study.stability.liggghts]
x = { "liggghts.timestep_fraction" = [0.02, 0.5] }
y = { "liggghts.t_contact" = [0.01] }
reference = { "liggghts.timestep_fraction" = 0.02 }
"""


@pytest.mark.liggghts
def test_tiny_stability_map_through_the_sweep(tmp_path):
    """Tiny accuracy and stability studies through the sweep.  Measured, not assumed: edmd without TC at r = 0.3 collapses, LIGGGHTS at
    dt = t_c / 2 is refused; the sweep's exit status ignores these outcomes."""
    path = tmp_path / "tinymap.toml"
    path.write_text(TINY_MAP)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "pycoupling", "sweep", str(path), "--out",
                           str(out), "--workers", "1"], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    table = pd.read_csv(out / "stability.csv")
    pts = table[table["role"] == "point"]

    def outcome(engine, **settings):
        sel = pts[(pts["engine"] == engine)
                  & (pts["settings"].map(json.loads).map(lambda s: all(
                      s.get(k.replace("__", ".")) == v for k, v in settings.items())))]
        assert len(sel) == 1
        return sel.iloc[0]["category"]

    assert outcome("edmd", edmd__tc=0.0, grains__restitution=0.3) == "collapse"
    assert outcome("edmd", edmd__tc=1e-4, grains__restitution=0.3) == "ok"
    assert outcome("liggghts", liggghts__timestep_fraction=0.5) == "refused"  # RefusedError
    assert outcome("liggghts", liggghts__timestep_fraction=0.02) == "ok"
    report = (out / "report.md").read_text()
    assert "## Where methods fail" in report and "figures/stability.png" in report
    assert (out / "figures" / "stability.png").stat().st_size > 0
    # the accuracy section: every point finished, with an error against its reference
    acc = pd.read_csv(out / "accuracy.csv")
    assert len(acc) == 4 and (acc["state"] == "done").all()
    assert acc["rel_error"].notna().all() and (acc["wall_time_s"] > 0).all()
    assert "## Speed against accuracy" in report and "figures/accuracy.png" in report
    # the collapsed run is a measured outcome, not listed among the sweep's failures
    assert "failed as measured outcomes" in proc.stdout

    # the report is built from plan.json and the run folders alone: without the sweep
    # file's copy (nothing to plan from) it comes out the same
    from pycoupling.cli import main

    (out / "sweep.toml").unlink()
    before = {name: (out / name).read_text() for name in ("stability.csv", "accuracy.csv")}
    assert main(["report", str(out)]) == 0
    assert {name: (out / name).read_text() for name in before} == before


def test_soft_grains_get_soft_particles_in_the_deck():
    """LIGGGHTS refuses Y < 5 MPa in SI units without 'soft_particles yes'
    (t_contact above about 0.022 t0 for 1 mm grains); the stability map needs them."""
    from pycoupling.bed import build_bed
    from pycoupling.liggghts.deck import SOFT_PARTICLES_PA, build_deck
    from pycoupling.scene import load_scene

    decks = {}
    for t_contact in (0.01, 0.1):
        scene = load_scene("saltation-log", {"box.width": 10.0, "bed.n_grains": 40,
                                             "liggghts.t_contact": t_contact})
        deck = build_deck(scene, build_bed(scene))
        decks[t_contact] = (deck.meta["youngs_modulus_pa"], deck.files["in.liggghts"])
    assert decks[0.01][0] > SOFT_PARTICLES_PA and "soft_particles" not in decks[0.01][1]
    assert decks[0.1][0] < SOFT_PARTICLES_PA and "soft_particles  yes" in decks[0.1][1]


@pytest.mark.liggghts
def test_the_time_step_check_switched_off_lets_liggghts_decide(tmp_path):
    """dt = t_contact / 2: the project's check refuses it by default (RefusedError
    before LIGGGHTS starts); with liggghts.timestep_check = false LIGGGHTS runs it
    and its own outcome is recorded (on this bed: grains lost within the first
    thousand steps).  The report's guard says where the check would have acted."""
    import shutil

    if shutil.which("liggghts") is None:
        pytest.skip("the liggghts binary is not installed")
    from pycoupling.errors import EngineError, RefusedError
    from pycoupling.report.study_report import guard_of
    from pycoupling.results import write_params
    from pycoupling.runner import run_scene
    from pycoupling.scene import load_scene

    sets = {"box.width": 10.0, "bed.n_grains": 40, "run.duration": 1.0, "fluid.u_star": 0.4,
            "liggghts.timestep_fraction": 0.5}
    outcomes = {}
    for check in (True, False):
        scene = load_scene("saltation-log", {**sets, "liggghts.timestep_check": check})
        folder = tmp_path / str(check)
        folder.mkdir()
        write_params(folder, {"scene": scene.to_dict()})
        with pytest.raises(EngineError) as err:
            run_scene(scene, "liggghts", folder)
        outcomes[check] = type(err.value)
        assert guard_of("liggghts", folder)[0] is True
        assert guard_of("liggghts", folder)[1] > 0.125
    assert outcomes[True] is RefusedError and outcomes[False] is not RefusedError
    fine = load_scene("saltation-log", {**sets, "liggghts.timestep_fraction": 0.02})
    write_params(tmp_path, {"scene": fine.to_dict()})
    (tmp_path / "bed.csv").write_text((tmp_path / "True" / "bed.csv").read_text())
    assert guard_of("liggghts", tmp_path)[0] is False
