"""Speed against accuracy (analysis.accuracy) on synthetic study points:
error propagation, the Pareto front, the cheapest accurate settings and the
settings that do not change the answer; and the study's expansion into runs."""
import json
import math

import numpy as np
import pandas as pd
import pytest

from analysis.accuracy import (accuracy_table, cheapest_accurate, engine_sentence, pareto_front,
                               relative_error, replica_spread, unchanged_settings)


def test_relative_error_propagates_both_error_bars():
    rel, err = relative_error(1.1, 0.011, 1.0, 0.01)
    assert rel == pytest.approx(0.1)
    # |1.1| sqrt(0.01^2 + 0.01^2)
    assert err == pytest.approx(1.1 * math.hypot(0.01, 0.01))
    assert math.isnan(relative_error(1.0, 0.1, 0.0, 0.1)[0])
    assert math.isnan(relative_error(1.0, math.nan, 1.0, 0.1)[1])
    # a zero flux: its error taken relative to the reference
    rel, err = relative_error(0.0, 0.05, 1.0, 0.1)
    assert rel == -1.0 and err == pytest.approx(math.hypot(0.05, 0.1))


def test_relative_error_bar_covers_the_truth():
    """Two independent estimates of the same flux: e / sigma_e is about
    standard normal (4000 draws; the 2-sigma coverage is 95 +- 1 %)."""
    rng = np.random.default_rng(3)
    s = 0.02
    z = []
    for _ in range(4000):
        q, q_ref = 1.0 + s * rng.normal(), 1.0 + s * rng.normal()
        rel, err = relative_error(q, s, q_ref, s)
        z.append(rel / err)
    assert 0.93 < np.mean(np.abs(z) <= 2.0) < 0.97


def test_pareto_front():
    cost = [1.0, 2.0, 3.0, 4.0, 2.0, np.nan]
    error = [0.5, 0.1, 0.1, 0.0, 0.3, 0.0]
    front = pareto_front(cost, error)
    # (2, 0.1) dominates (3, 0.1) and (2, 0.3); nan never on the front
    assert front.tolist() == [True, True, False, True, False, False]
    # the sign of the error does not matter, only its size
    assert pareto_front([1, 2], [-0.2, 0.1]).tolist() == [True, True]
    assert pareto_front([1, 2], [-0.05, 0.1]).tolist() == [True, False]


def points(rows):
    base = {"settings": "{}", "saturated": True, "reference_folder": "ref"}
    return pd.DataFrame([{**base, **r} for r in rows])


SYNTH = [
    {"engine": "edmd", "role": "reference", "label": "reference", "folder": "ref",
     "state": "done", "wall_time_s": 100.0, "Q_s": 1.0, "Q_s_err": 0.01},
    {"engine": "edmd", "role": "point", "label": "edmd.sleep=true", "folder": "a",
     "state": "done", "wall_time_s": 20.0, "Q_s": 1.03, "Q_s_err": 0.01},
    {"engine": "edmd", "role": "point", "label": "edmd.dt_drag=0.05", "folder": "b",
     "state": "done", "wall_time_s": 10.0, "Q_s": 1.2, "Q_s_err": 0.01},
    {"engine": "edmd", "role": "point", "label": "edmd.tc=0.001", "folder": "c",
     "state": "done", "wall_time_s": 90.0, "Q_s": 1.005, "Q_s_err": 0.01},
    {"engine": "edmd", "role": "point", "label": "edmd.tc=0", "folder": "d",
     "state": "failed", "wall_time_s": 0.1, "Q_s": math.nan, "Q_s_err": math.nan},
]


def test_accuracy_table_cheapest_and_unchanged():
    table = accuracy_table(points(SYNTH))
    by = table.set_index("label")
    assert by.loc["edmd.sleep=true", "rel_error"] == pytest.approx(0.03)
    assert by.loc["reference", "rel_error"] == 0.0
    assert by.loc["reference", "rel_error_err"] == pytest.approx(0.01)
    # 3 % off at sigma_e = 1.46 %: more than 2 sigma: it changes the answer, yet within 5 %
    assert by.loc["edmd.sleep=true", "agrees"] is False or not by.loc["edmd.sleep=true", "agrees"]
    assert by.loc["edmd.sleep=true", "accurate"]
    assert by.loc["edmd.tc=0.001", "agrees"]
    assert not by.loc["edmd.dt_drag=0.05", "accurate"]
    # failed points carry no error and are never on the front
    assert math.isnan(by.loc["edmd.tc=0", "rel_error"]) and not by.loc["edmd.tc=0", "pareto"]
    # front: b (cheapest), a, c (more accurate than a), ref (exact) all undominated
    assert set(table[table["pareto"]]["label"]) == {"edmd.dt_drag=0.05", "edmd.sleep=true",
                                                     "edmd.tc=0.001", "reference"}
    best = cheapest_accurate(table, "edmd")
    assert best["label"] == "edmd.sleep=true" and best["wall_time_s"] == 20.0
    same, differ = unchanged_settings(table, "edmd")
    assert same == ["edmd.tc=0.001"]
    assert set(differ) == {"edmd.sleep=true", "edmd.dt_drag=0.05"}
    text = engine_sentence(table, "edmd")
    assert "`edmd.sleep=true`" in text and "`edmd.tc=0.001`" in text and "edmd.tc=0" in text


def test_no_accurate_setting_and_a_failed_reference():
    rows = [dict(SYNTH[0]), dict(SYNTH[2])]
    table = accuracy_table(points(rows))
    # the reference itself is within any tolerance
    assert cheapest_accurate(table, "edmd")["role"] == "reference"
    rows[0].update(state="failed", Q_s=math.nan, Q_s_err=math.nan)
    table = accuracy_table(points(rows))
    assert cheapest_accurate(table, "edmd") is None
    assert "did not finish" in engine_sentence(table, "edmd")


STUDY = """
name = "acc"
engines = ["edmd", "liggghts"]
[set]
box.width = 10.0
bed.n_grains = 40
run.duration = 2.0
[profile.log]
scene = "saltation-log"
u_star = [0.2]
[study.accuracy]
profile = "log"
u_star = 0.3
set = { "run.duration" = 3.0 }
[study.accuracy.edmd]
reference = { "edmd.dt_drag" = 0.005, "edmd.sleep" = false }
vary = { "edmd.dt_drag" = [0.005, 0.05], "edmd.sleep" = [true] }
variants = [{ "edmd.sleep" = true, "edmd.sleep_margin" = 0.25 }]
[study.accuracy.liggghts]
reference = { "liggghts.timestep_fraction" = 0.02 }
vary = { "liggghts.t_contact" = [0.02] }
"""


def test_accuracy_study_expands_into_runs(tmp_path):
    from pycoupling.studies import study_points
    from pycoupling.sweep import plan
    from pycoupling.sweepfile import SweepError, load_sweep

    path = tmp_path / "acc.toml"
    path.write_text(STUDY)
    spec = load_sweep(path)
    runs = plan(spec)
    acc = [r for r in runs if r.study == "accuracy"]
    # edmd: reference + dt_drag 0.05 + sleep + sleep/sleep_margin (dt_drag 0.005 is the
    # reference itself); liggghts: reference + t_contact
    assert len(acc) == 6
    assert all(r.folder_name.startswith("accuracy-") for r in acc)
    pts = study_points(spec)
    ref = next(p for p in pts if p.engine == "edmd" and p.role == "reference")
    assert ref.run.scene.edmd.dt_drag == 0.005 and ref.run.scene.edmd.sleep is False
    assert ref.run.scene.run.duration == 3.0 and ref.run.scene.fluid.u_star == 0.3
    both = next(p for p in pts if p.label == "edmd.sleep=true, edmd.sleep_margin=0.25")
    assert both.run.scene.edmd.sleep and both.run.scene.edmd.sleep_margin == 0.25
    assert both.run.scene.edmd.dt_drag == 0.005  # the rest from the reference
    assert both.reference_folder == ref.folder and both.row()["reference_hash"] == ref.run.hash
    assert [r.role for r in acc].count("reference") == 2  # plan.json: a failed reference fails
    assert json.loads(both.row()["settings"]) == {"edmd.sleep": True, "edmd.sleep_margin": 0.25}
    path.write_text(STUDY.replace('"edmd.sleep" = [true]', '"edmd.sleep" = true'))
    with pytest.raises(SweepError, match="vary.edmd.sleep"):
        plan(load_sweep(path))
    path.write_text(STUDY.replace('profile = "log"\nu_star = 0.3', 'profile = "nope"\nu_star = 0.3'))
    with pytest.raises(SweepError, match="study.accuracy.profile"):
        plan(load_sweep(path))


def test_replicas_give_the_reference_and_widen_the_error_bars():
    rows = SYNTH[:3] + [
        {"engine": "edmd", "role": "replica", "label": "bed.seed=2", "folder": "r2",
         "state": "done", "wall_time_s": 5.0, "Q_s": 1.04, "Q_s_err": 0.01},
        {"engine": "edmd", "role": "replica", "label": "bed.seed=3", "folder": "r3",
         "state": "done", "wall_time_s": 5.0, "Q_s": 0.96, "Q_s_err": 0.01}]
    table = accuracy_table(points(rows))
    # reference 1.0 and replicas 1.04, 0.96 (own errors 0.01): mean 1, s = 0.04, error
    # 0.04 / sqrt(3); the bed scatter beyond the runs' own noise sqrt(0.04^2 - 0.01^2)
    bed = math.sqrt(0.04 ** 2 - 0.01 ** 2)
    assert table["Q_ref"].iloc[0] == pytest.approx(1.0)
    assert table["run_spread"].iloc[0] == pytest.approx(bed)
    assert table["Q_ref_err"].iloc[0] == pytest.approx(0.04 / math.sqrt(3))
    assert replica_spread(table) == pytest.approx(bed)
    by = table.set_index("label")
    # 3 % off: beyond 2 sigma of the runs' own errors, within 2 sigma with the scatter
    e, s = by.loc["edmd.sleep=true", "rel_error"], by.loc["edmd.sleep=true", "rel_error_err"]
    assert e == pytest.approx(0.03)
    assert s == pytest.approx(1.03 * math.hypot(math.hypot(0.01, bed) / 1.03, 0.04 / math.sqrt(3)))
    assert by.loc["edmd.sleep=true", "agrees"]
    assert by.loc["bed.seed=2", "rel_error"] == pytest.approx(0.04)
    # the cheap replicas are the reference's settings: not candidates
    assert not table[table["role"] == "replica"]["pareto"].any()
    assert cheapest_accurate(table, "edmd")["label"] == "edmd.sleep=true"
    assert "on 3 beds scatter by 3.9% between beds" in engine_sentence(table, "edmd")
    # a lone reference is its own Q_ref, exactly
    lone = accuracy_table(points(SYNTH[:2])).set_index("label")
    assert lone.loc["reference", "rel_error"] == 0.0 and lone.loc["reference", "run_spread"] == 0.0
