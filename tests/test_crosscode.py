"""Cross-code validation (issue 10, parts 1 to 4): edmd.match in ordinary runs,
LIGGGHTS' short contacts in the bed decks, the [study.matched] and
[study.hard_limit] studies of a sweep, the pure estimators of the verdict
(analysis.crosscode) and the report section 'Why the engines differ'."""
import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest

from pycoupling.matching import match_record
from pycoupling.runner import run_scene
from pycoupling.scene import SceneError, load_scene

SMALL = {"box.width": 10.0, "bed.n_grains": 40, "run.duration": 2.0,
         "run.output_interval": 0.05, "grains.mass_model": "sphere", "fluid.u_star": 0.5}


def small_scene(**more):
    return load_scene("saltation-log", {**SMALL, **more})


# -- part 1: edmd.match in pycoupling run ------------------------------------------------
def test_matched_run_uses_the_fitted_rule_and_records_it(tmp_path):
    """A run with edmd.match = 'liggghts' is, event for event, the run with the
    match's (r, mu, beta0) written into [grains]; the summary says so."""
    matched = small_scene(**{"edmd.match": "liggghts"})
    rec = match_record(matched)
    explicit = small_scene(**{"grains.restitution": rec["restitution"],
                              "grains.friction": rec["friction"], "grains.beta0": rec["beta0"]})
    a = run_scene(matched, "edmd", tmp_path / "matched")
    b = run_scene(explicit, "edmd", tmp_path / "explicit")
    c = run_scene(small_scene(), "edmd", tmp_path / "own")
    ta, tb, tc = (pd.read_csv(tmp_path / n / "timeseries.csv") for n in ("matched", "explicit",
                                                                          "own"))
    physics = [c for c in ta.columns if c != "wall_s"]
    pd.testing.assert_frame_equal(ta[physics], tb[physics])  # the same collisions, to the bit
    assert not ta["flux"].equals(tc["flux"])  # and not the scene's own rule (beta0 0.35)
    assert a["events"] == b["events"] != c["events"]
    assert a["match"]["name"] == "liggghts" and a["match"]["beta0"] == rec["beta0"]
    assert b["match"] is None and c["match"] is None
    assert a["scene"]["edmd"]["match"] == "liggghts"  # the scene as given, resolved in match


def test_a_match_made_for_other_settings_is_refused_before_anything_is_written(tmp_path):
    scene = small_scene(**{"edmd.match": "liggghts", "liggghts.t_contact": 0.005})
    with pytest.raises(SceneError, match="liggghts.t_contact = 0.005 is not allowed"):
        run_scene(scene, "edmd", tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_a_match_needs_spheres_which_3d_grains_always_are():
    from pycoupling.matching import apply_match

    with pytest.raises(SceneError, match="mass_model = 'disk' is not allowed"):
        apply_match(load_scene("saltation-log", {**SMALL, "grains.mass_model": "disk",
                                                 "edmd.match": "liggghts"}))
    scene = load_scene("saltation-log-3d", {"grains.mass_model": "disk",
                                            "edmd.match": "liggghts"})
    matched = apply_match(scene)  # spheres in 3D, whatever mass_model says
    assert matched.grains.beta0 != scene.grains.beta0 and matched.edmd.match == "none"


# -- part 2: short contacts in the bed decks ----------------------------------------------
def test_short_contacts_get_hard_particles_in_the_bed_deck():
    """LIGGGHTS refuses Y > 1 GPa in SI units without 'hard_particles yes'
    (t_contact below about 0.004 t0 for 1 mm grains: Y ~ t_contact^-5/2)."""
    from pycoupling.bed import build_bed
    from pycoupling.liggghts.deck import HARD_PARTICLES_PA, build_deck

    for t_contact, hard in ((0.005, False), (0.0025, True)):
        scene = small_scene(**{"liggghts.t_contact": t_contact})
        deck = build_deck(scene, build_bed(scene))
        text = deck.files["in.liggghts"]
        assert (deck.meta["youngs_modulus_pa"] > HARD_PARTICLES_PA) == hard
        assert ("hard_particles  yes" in text) == hard
        assert "soft_particles" not in text
        if hard:  # the flag must come before the material properties
            assert text.index("hard_particles") < text.index("youngsModulus")


@pytest.mark.liggghts
def test_a_short_contact_bed_run_finishes(tmp_path):
    """t_contact = 0.002 t0 (Y = 2 GPa): the run finishes and moves grains
    (without the flag LIGGGHTS stops at once: 'youngsModulus <= 1e9 required')."""
    if shutil.which("liggghts") is None:
        pytest.skip("the liggghts binary is not on the PATH")
    summary = run_scene(small_scene(**{"liggghts.t_contact": 0.002, "run.duration": 1.0}),
                        "liggghts", tmp_path / "run")
    assert summary["status"] == "ok"
    assert summary["youngs_modulus_pa"] > 1e9
    ts = pd.read_csv(tmp_path / "run" / "timeseries.csv")
    assert ts["t"].iloc[-1] == pytest.approx(1.0) and ts["flux"].iloc[-1] > 0


# -- the studies in a sweep file --------------------------------------------------------
TINY = """
name = "tinycross"
engines = ["edmd", "liggghts"]
[set]
box.width = 10.0
bed.n_grains = 40
run.duration = 2.0
run.output_interval = 0.05
grains.mass_model = "sphere"
[profile.log]
scene = "saltation-log"
u_star = [{u_star}]
{engine}
[study.matched]
match = "liggghts"
[study.matched.snapshots]
points = [{{ profile = "log", u_star = 0.5 }}]
set = {{ "run.duration" = 1.0, "run.snapshot_interval" = 0.05 }}
window = 0.5
[study.hard_limit]
points = [{{ profile = "log", u_star = 0.5 }}]
replicas = 2
t_contact = {t_contact}
check = {{ t_contact = [0.01], timestep_fraction = [0.025] }}
{edmd}
"""


def tiny_sweep(tmp_path, u_star="0.4, 0.5", t_contact="[0.01, 0.005, 0.0025]", engine="",
               edmd=""):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY.format(u_star=u_star, t_contact=t_contact, engine=engine, edmd=edmd))
    return path


def test_matched_study_runs_edmd_beside_every_flux_law_pair(tmp_path):
    from pycoupling.crosscode import crosscode_points
    from pycoupling.sweep import plan
    from pycoupling.sweepfile import load_sweep

    spec = load_sweep(tiny_sweep(tmp_path))
    runs = {r.hash: r for r in plan(spec)}
    pairs = [p for p in crosscode_points(spec) if p.study == "matched" and p.role == "pair"]
    assert len(pairs) == 6  # 2 u* x (own, matched, LIGGGHTS)
    for u in (0.4, 0.5):
        by = {p.label: p for p in pairs if p.u_star == u}
        own, matched, lig = by["own"], by["matched"], by["liggghts"]
        # the own and LIGGGHTS runs are the flux-law runs themselves
        assert runs[own.run.hash].study == "" and runs[lig.run.hash].study == ""
        assert runs[matched.run.hash].study == "matched"
        assert matched.run.scene == own.run.scene.replace(**{"edmd.match": "liggghts"})
        assert own.reference_hash == matched.reference_hash == lig.run.hash
    # the snapshot runs: all three on the same bed, with their snapshots
    snaps = [p for p in crosscode_points(spec) if p.role == "snapshots"]
    assert sorted(p.label for p in snaps) == ["liggghts", "matched", "own"]
    assert all(p.run.scene.run.snapshot_interval == 0.05 for p in snaps)
    assert len({p.run.scene.bed.seed for p in snaps}) == 1


def test_hard_limit_study_plans_beds_durations_checks_and_variants(tmp_path):
    from pycoupling.crosscode import crosscode_points
    from pycoupling.sweep import plan
    from pycoupling.sweepfile import load_sweep

    spec = load_sweep(tiny_sweep(tmp_path, edmd='[study.hard_limit.edmd]\nown = {}\n'
                                 'matched = { "edmd.match" = "liggghts" }\n'
                                 'nosleep = { "edmd.match" = "liggghts", "edmd.sleep" = false }'))
    planned = {r.hash: r for r in plan(spec)}
    pts = [p for p in crosscode_points(spec) if p.study == "hard_limit"]
    lig = [p for p in pts if p.engine == "liggghts" and p.role == "replica"]
    assert sorted((p.seed, p.x) for p in lig) == [(s, t) for s in (1, 2)
                                                   for t in (0.0025, 0.005, 0.01)]
    for p in lig:
        assert p.run.scene.liggghts.t_contact == p.x and p.run.scene.bed.seed == p.seed
        assert p.run.scene.liggghts.timestep_fraction == 0.05
    # bed 1 at the scene's t_contact is the flux-law run at that u*
    first = next(p for p in lig if p.seed == 1 and p.x == 0.01)
    assert planned[first.run.hash].study == ""
    check = [p for p in pts if p.role == "timestep"]  # on every bed, against its replica
    assert sorted(p.seed for p in check) == [1, 2]
    for p in check:
        ref = next(q for q in lig if q.run.hash == p.reference_hash)
        assert (ref.seed, ref.x) == (p.seed, 0.01) and p.x == 0.01
        assert p.run.scene.liggghts.timestep_fraction == 0.025
    assert next(p for p in check if p.seed == 1).reference_hash == first.run.hash
    edmd = [p for p in pts if p.engine == "edmd"]
    assert sorted((p.label, p.seed) for p in edmd) == [(v, s) for v in ("matched", "nosleep",
                                                                        "own") for s in (1, 2)]
    for p in edmd:  # each edmd run is compared with LIGGGHTS on its own bed
        ref = next(q for q in lig if q.run.hash == p.reference_hash)
        assert ref.seed == p.seed and ref.x == 0.01
        assert p.run.scene.bed == ref.run.scene.bed
    nosleep = next(p for p in edmd if p.label == "nosleep")
    assert not nosleep.run.scene.edmd.sleep and nosleep.run.scene.edmd.match == "liggghts"


@pytest.mark.parametrize("change,message", [
    ({"t_contact": "[0.01, 0.005]"}, "at least 3 contact durations"),
    ({"t_contact": "[0.02, 0.005, 0.0025]"}, "must hold the scene's liggghts.t_contact = 0.01"),
    ({"edmd": '[study.hard_limit.edmd]\nown = {}'}, "lacks \\['matched'\\]"),
    ({"edmd": '[study.hard_limit.edmd]\nown = {}\nmatched = {}'}, "needs edmd.match"),
    # the match was fitted to LIGGGHTS at t_contact = 0.01: LIGGGHTS runs at 0.005 are refused
    ({"engine": '[engine.liggghts]\n"liggghts.t_contact" = 0.005'},
     "liggghts.t_contact = 0.005 is not allowed with edmd.match"),
])
def test_bad_cross_code_studies_name_the_key(tmp_path, change, message):
    from pycoupling.sweep import plan
    from pycoupling.sweepfile import SweepError, load_sweep

    with pytest.raises(SweepError, match=message):
        plan(load_sweep(tiny_sweep(tmp_path, **change)))


def test_unknown_keys_few_beds_and_one_engine_are_refused(tmp_path):
    from pycoupling.sweep import plan
    from pycoupling.sweepfile import SweepError, load_sweep

    text = tiny_sweep(tmp_path).read_text()
    for old, new, message in (("replicas = 2", "replicas = 1", "at least 2 beds"),
                              ("window = 0.5", "window = 0.5\nwindows = 1", "unknown keys"),
                              ('engines = ["edmd", "liggghts"]', 'engines = ["edmd"]',
                               "lacks liggghts"),
                              ("window = 0.5", "window = 5.0", "window = 5.0")):
        path = tmp_path / "bad.toml"
        path.write_text(text.replace(old, new))
        with pytest.raises(SweepError, match=message):
            plan(load_sweep(path))


# -- the verdict's estimators ---------------------------------------------------------------
def test_ratio_and_its_error():
    from analysis.crosscode import ratio

    r, e = ratio(3.0, 0.3, 2.0, 0.1)
    assert r == 1.5 and e == pytest.approx(1.5 * math.hypot(0.1, 0.05), rel=1e-12)
    assert all(math.isnan(v) for v in ratio(1.0, 0.1, 0.0, 0.1))  # no transport: undefined


def test_the_hard_limit_is_linear_in_the_measurements():
    from analysis.hard_limit import extrapolate_hard_limit, limit_weights

    t = np.array([0.0025, 0.005, 0.01])
    q = np.array([0.84, 1.01, 1.16])
    err = np.array([0.04, 0.06, 0.05])
    fit = extrapolate_hard_limit(t, q, err, 1)
    a = limit_weights(t, err, 1)
    assert a @ q == pytest.approx(fit.value, rel=1e-12)
    assert math.sqrt(np.sum((a * err) ** 2)) == pytest.approx(fit.error, rel=1e-12)


def test_softness_factor_error_holds_the_correlation_with_the_fit():
    """F = Q(0) / Q(t_s) with Q(0) fitted through Q(t_s) itself: the error
    bar of the delta method against the scatter of F over 4000 noisy trials
    (relative precision of a standard deviation from 4000 samples: 1.1 %; the
    delta method's own bias at 3-4 % errors is below 1 %)."""
    from analysis.crosscode import softness_factor
    from analysis.hard_limit import extrapolate_hard_limit

    t = np.array([0.0025, 0.005, 0.01])
    truth = 1.0 + 30.0 * t
    err = np.array([0.03, 0.035, 0.04])
    rng = np.random.default_rng(7)
    values, errors = [], []
    for _ in range(4000):
        q = truth + rng.normal(size=3) * err
        fit = extrapolate_hard_limit(t, q, err, 1)
        f, e = softness_factor(t, q, err, 0.01, fit)
        values.append(f)
        errors.append(e)
    assert np.mean(values) == pytest.approx(1.0 / 1.3, rel=0.01)
    assert np.std(values) == pytest.approx(np.median(errors), rel=0.05)
    # ignoring the correlation would understate it: the longest duration enters the
    # extrapolated Q(0) with a negative weight, so Q(0) and Q(t_s) are anticorrelated
    naive = (1 / 1.3) * math.hypot(extrapolate_hard_limit(t, truth, err, 1).error,
                                   0.04 / 1.3)
    assert naive < 0.9 * np.std(values)


def _synthetic(rule=1.25, slope=20.0, left=0.9, offsets=(1.0, 0.6, 1.4), rel=1e-4):
    """Fluxes with known factors on beds whose offsets act on both engines alike."""
    lig, edmd = [], []
    for seed, b in enumerate(offsets, start=1):
        for t in (0.0025, 0.005, 0.01):
            q = 2.0 * b * (1 + slope * t)
            lig.append({"seed": seed, "t_contact": t, "Q_s": q, "Q_s_err": rel * q})
        q_m = left * 2.0 * b
        edmd += [{"seed": seed, "variant": "matched", "Q_s": q_m, "Q_s_err": rel * q_m},
                 {"seed": seed, "variant": "own", "Q_s": rule * q_m, "Q_s_err": rel * q_m}]
    return pd.DataFrame(edmd), pd.DataFrame(lig)


def test_verdict_recovers_known_factors_bed_by_bed():
    from analysis.crosscode import why_they_differ

    edmd, lig = _synthetic()
    v = why_they_differ(edmd, lig, 0.01)
    soft = 1.0 / 1.2  # Q(0) / Q(0.01) for Q = Q0 (1 + 20 t)
    expect = {"rule": 1.25, "softness": soft, "hard": 0.9, "matched": 0.9 * soft,
              "scene": 1.25 * 0.9 * soft, "hard_own": 1.25 * 0.9}
    for name, value in expect.items():
        assert v.value(name)["value"] == pytest.approx(value, rel=1e-6), name
    b = v.beds  # R_scene = F_rule F_soft R_hard on every bed, to round-off
    np.testing.assert_allclose(b["scene"], b["rule"] * b["softness"] * b["hard"], rtol=1e-12)
    assert v.value("rule")["verdict"] == "measured"
    assert v.value("softness")["verdict"] == "measured"
    assert v.value("hard")["verdict"] == "unexplained"
    # the beds differ by +-40 %, the per-bed ratios not at all: the paired error
    # stays at the runs' level while the ratio of the means over beds carries the offsets
    r = v.value("scene")
    assert r["error"] < 1e-3 * r["value"] and r["of_means_err"] > 0.1 * r["value"]
    # nothing left when the matched hard grains meet LIGGGHTS' hard limit
    v1 = why_they_differ(*_synthetic(left=1.0), 0.01)
    assert v1.value("hard")["verdict"] == "none left"
    assert v1.value("hard")["value"] == pytest.approx(1.0, rel=1e-6)


def test_a_scatter_of_the_per_bed_ratios_enters_the_error_bar():
    """A bed-to-bed difference acting on one engine only: the error of the
    ratio is at least the standard error of the per-bed ratios."""
    from analysis.crosscode import bed_scatter_fraction, why_they_differ

    edmd, lig = _synthetic(rule=1.0, left=1.0)
    edmd.loc[edmd["seed"] == 3, "Q_s"] *= 1.3  # edmd alone is 30 % higher on bed 3
    v = why_they_differ(edmd, lig, 0.01)
    r = v.value("scene")
    per_bed = v.beds["scene"].to_numpy()
    assert r["error"] == pytest.approx(per_bed.std(ddof=1) / math.sqrt(3), rel=1e-9)
    assert r["verdict"] == "agree"  # one odd bed in three: 95 % interval (t, 2 dof) holds 1
    assert bed_scatter_fraction(v, "scene") == pytest.approx(per_bed.std(ddof=1) /
                                                            per_bed.mean(), rel=1e-3)


def test_timestep_check_pairs_the_beds():
    """Per bed Q(dt/2) / Q(dt), combined over beds: a change common to every bed
    is resolved through a large scatter between beds; one bed decides nothing."""
    from analysis.crosscode import timestep_check

    ref = np.array([1.0, 0.6, 1.4])
    same = timestep_check(pd.DataFrame({"Q_ref": ref, "Q_ref_err": 0.01 * ref,
                                        "Q_s": ref * [1.02, 0.99, 1.0], "Q_s_err": 0.01 * ref}))
    assert same["converged"] is True and abs(same["change"]) < 0.02 and same["n_beds"] == 3
    assert same["bound"] == pytest.approx(max(-same["lo"], same["hi"]))
    moved = timestep_check(pd.DataFrame({"Q_ref": ref, "Q_ref_err": 0.01 * ref,
                                         "Q_s": 0.8 * ref, "Q_s_err": 0.01 * ref}))
    assert moved["converged"] is False and moved["change"] == pytest.approx(-0.2)
    one = timestep_check(pd.DataFrame({"Q_ref": [1.0], "Q_ref_err": [0.01], "Q_s": [0.5],
                                       "Q_s_err": [0.01]}))
    assert one["converged"] is None and one["n_beds"] == 1


def test_the_verdict_reads_a_continued_run_over_its_planned_length(tmp_path):
    """A flux-law run that the sweep continued (480 t0) is judged by the
    cross-code studies over its planned 120 t0, like their own runs: the
    analysis of the series' first part, not of the whole."""
    from analysis.saturation import detect_saturation
    from pycoupling.report.runs import at_planned_length

    rng = np.random.default_rng(3)
    t = np.arange(0.25, 480.0 + 1e-9, 0.25)
    flux = np.where(t <= 120.0, 1.0, 2.0) + 0.05 * rng.standard_normal(t.size)
    for name in ("continued", "own"):
        (tmp_path / "runs" / name).mkdir(parents=True)
    pd.DataFrame({"t": t, "flux": flux}).to_csv(tmp_path / "runs" / "continued" /
                                                "timeseries.csv", index=False)
    frame = pd.DataFrame({"folder": ["continued", "own"], "state": ["done", "done"],
                          "duration": [480.0, 120.0], "planned_duration": [120.0, 120.0],
                          "Q_s": [1.9, 0.7], "Q_s_err": [0.01, 0.02], "saturated": [True, False],
                          "reasons": ["", "short"]})
    got = at_planned_length(tmp_path, frame)
    first = detect_saturation(t[t <= 120.0], flux[t <= 120.0])
    assert got.loc[0, "Q_s"] == pytest.approx(first.mean, rel=1e-12)
    assert got.loc[0, "Q_s_err"] == pytest.approx(first.error, rel=1e-12)
    assert abs(got.loc[0, "Q_s"] - 1.0) < 5 * got.loc[0, "Q_s_err"]  # the first plateau
    assert got.loc[0, "duration"] == 120.0
    # a run at its planned length is left as it was (its folder has no series at all)
    assert got.loc[1].to_dict() == frame.loc[1].to_dict()


# -- end to end: a tiny sweep with both studies and its report ------------------------------
@pytest.mark.liggghts
def test_tiny_cross_code_sweep_and_its_verdict(tmp_path):
    """Both studies through the sweep on the real engines (one u*, 2 beds,
    2 t0 runs: the numbers mean nothing, the plumbing is what is tested),
    then the report rebuilt from plan.json and the run folders alone."""
    import subprocess
    import sys

    if shutil.which("liggghts") is None:
        pytest.skip("the liggghts binary is not on the PATH")
    path = tiny_sweep(tmp_path, u_star="0.5")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "pycoupling", "sweep", str(path), "--out",
                           str(out), "--workers", "1"], capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    check_tiny_sweep(out)


def check_tiny_sweep(out):
    """The assertions of the test above, on a sweep folder."""
    plan = json.loads((out / "plan.json").read_text())
    # 2 flux-law, 1 matched, 3 with snapshots, 5 + 2 LIGGGHTS (bed 1 at 0.01 is the
    # flux-law run; the time-step check on both beds), 2 edmd (own and matched on bed 2;
    # bed 1's are the flux-law and the matched run)
    assert len(plan["runs"]) == 15
    report = (out / "report.md").read_text()
    assert "## Why the engines differ" in report and "figures/hard_limit.png" in report
    verdict = pd.read_csv(out / "verdict.csv")
    forms = verdict.set_index("name")
    assert {"scene", "matched", "hard", "rule", "softness"} <= set(forms.index)
    assert (forms["n_beds"] == 2).all() and np.isfinite(forms["value"]).all()
    # the three forms and the factors hold together: R_scene = F_rule F_soft R_hard per bed
    beds = pd.read_csv(out / "verdict_beds.csv")
    np.testing.assert_allclose(beds["scene"], beds["rule"] * beds["softness"] * beds["hard"],
                               rtol=2e-5)  # the CSV's six significant digits, three times
    matched = pd.read_csv(out / "matched.csv")
    assert len(matched) == 1
    assert np.isfinite(matched[["scene", "matched", "rule"]].to_numpy()).all()
    checks = pd.read_csv(out / "timestep_check.csv")
    assert len(checks) == 1 and checks["timestep_fraction"].iloc[0] == 0.025
    assert checks["n_beds"].iloc[0] == 2 and np.isfinite(checks["change"].iloc[0])
    grains = pd.read_csv(out / "grains_matched.csv")
    assert sorted(grains["variant"]) == ["liggghts", "matched", "own"]
    np.testing.assert_allclose(grains["snapshot_interval"], 0.05, rtol=1e-9)
    np.testing.assert_allclose(grains["t_min"], 0.5, rtol=1e-9)  # the last window = 0.5 t0
    for name in ("hard_limit.png", "matched_ratio.png", "grains_matched_pdf_log_u0.5.png"):
        assert (out / "figures" / name).stat().st_size > 0
    # the matched edmd run recorded its match; the runs that the studies share with
    # the flux laws ran once
    folders = {r["hash"]: r["folder"] for r in plan["runs"]}
    matched_hash = next(p["hash"] for p in plan["points"] if p["label"] == "matched"
                        and p["role"] == "pair")
    s = json.loads((out / "runs" / folders[matched_hash] / "summary.json").read_text())
    assert s["match"]["name"] == "liggghts"
    from pycoupling.cli import main

    (out / "sweep.toml").unlink()
    before = (out / "verdict.csv").read_text()
    assert main(["report", str(out)]) == 0
    assert (out / "verdict.csv").read_text() == before
