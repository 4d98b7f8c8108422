"""The report's 'Fluid feedback' section (pycoupling/report/feedback_report.py)
and the shipped sweep `feedback`: the Q* and Shields conversions against hand
calculations, the published laws at a point, the laws in u* and in Theta on
synthetic points, the shipped sweep's plan on both engines, and the section
built from a tiny real edmd sweep, also with its runs copied as LIGGGHTS runs
(the keys a LIGGGHTS run with feedback will write are the same)."""
from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest

from analysis.dimensionless import Fluid, dimensionless_flux as sand_flux
from analysis.feedback_charts import bed_stress_chart, qstar_chart
from analysis.feedback_laws import (dimensionless_flux, laminar_cubic_guide, mpm, owen_ratio,
                                    relative_half_width, shields_number, wong_parker)
from analysis.replicas import combine_replicas
from pycoupling.fluid_column import relations
from pycoupling.report.feedback_report import law_table
from pycoupling.report.sweep_report import write_report
from pycoupling.scene import load_scene
from pycoupling.sweep import plan
from pycoupling.sweepfile import load_sweep
from test_sweep import sweep_cmd


# -- the conversions ---------------------------------------------------------------
def test_q_star_of_the_project_flux_against_a_hand_calculation():
    """Q = 0.46 (the log feedback scene's flux at u* = 0.6), sphere masses,
    s = 2.65.  By hand: rho_p = 6/pi = 1.909859 m/d^3, sqrt(s - 1) =
    sqrt(1.65) = 1.284523, so Q* = 0.46 / (1.909859 x 1.284523) = 0.46 x
    0.4076189 = 0.187505."""
    got = float(dimensionless_flux(0.46, 6 / math.pi, 2.65))
    assert got == pytest.approx(0.187505, rel=1e-5)  # the hand value's 6 digits
    # disk masses (a disk of diameter d in the slab one d thick): rho_p = 4/pi,
    # Q* = 0.46 x 0.7853982 / 1.284523 = 0.281258 by hand
    assert float(dimensionless_flux(0.46, 4 / math.pi, 2.65)) == pytest.approx(0.281258,
                                                                              rel=1e-5)
    # the same number in SI units: fine sand in water (docs/model.md: d = 0.17 mm),
    # q = Q m / (t0 d) kg/(m s) with m = rho_s pi d^3 / 6 and t0 = sqrt(d/g);
    # exact algebra, so equal to round-off (1e-12)
    d, g, rho_s, rho_w = 0.17e-3, 9.81, 2650.0, 1000.0
    m, t0 = rho_s * math.pi * d ** 3 / 6, math.sqrt(d / g)
    q_si = 0.46 * m / (t0 * d)
    q_star_si = q_si / (rho_s * d * math.sqrt((rho_s / rho_w - 1) * g * d))
    assert got == pytest.approx(q_star_si, rel=1e-12)
    # and analysis/dimensionless.py's k Q / sqrt(s - 1) for a fluid of s = 2.65
    assert got == pytest.approx(float(sand_flux(0.46, Fluid("s=2.65", 1000.0))), rel=1e-12)
    with pytest.raises(ValueError, match="density_ratio"):
        dimensionless_flux(1.0, 1.9, 1.0)


def test_shields_numbers_against_hand_values_and_the_fluid_columns_relations():
    """log u* = 0.6: Theta = 0.36 / 1.65 = 0.218182; parabolic u* = 2.5,
    tau = 1 t0: Theta = 2.65 x 2.5 / (9 x 1.65) = 6.625 / 14.85 = 0.446128."""
    assert float(shields_number("log", 0.6, 2.65)) == pytest.approx(0.218182, rel=1e-5)
    assert float(shields_number("parabolic", 2.5, 2.65, 1.0)) == pytest.approx(0.446128,
                                                                               rel=1e-5)
    # the same numbers as the fluid's own relations (pycoupling.fluid_column) of the
    # shipped scenes, and at another s and tau: two formulas of one quantity, round-off
    for name, profile, u, over in (("saltation-log-feedback", "log", 0.6, {}),
                                   ("saltation-parabolic-feedback", "parabolic", 2.5, {}),
                                   ("saltation-log-feedback", "log", 0.8,
                                    {"fluid.density_ratio": 4.0}),
                                   ("saltation-parabolic-feedback", "parabolic", 3.0,
                                    {"fluid.density_ratio": 1.5, "fluid.tau": 2.0})):
        s = load_scene(name, {"fluid.u_star": u, **over})
        rel = relations(s)
        assert float(shields_number(profile, u, rel["density_ratio"], s.fluid.tau)) == \
            pytest.approx(rel["shields_number"], rel=1e-12)


def test_the_published_laws_at_a_point():
    """At Theta = 0.2, by hand: MPM 8 x 0.153^1.5 = 8 x 0.153 x 0.391152 =
    0.478770; Wong & Parker 3.97 x 0.1505^1.5 = 3.97 x 0.1505 x 0.387943 =
    0.231790.  Below their thresholds both are 0.  The laminar guide is a
    slope: doubling Theta multiplies it by 2^3 = 8."""
    assert float(mpm(0.2)) == pytest.approx(0.478770, rel=1e-5)
    assert float(wong_parker(0.2)) == pytest.approx(0.231790, rel=1e-5)
    assert float(mpm(0.04)) == 0.0 and float(wong_parker(0.049)) == 0.0
    assert float(laminar_cubic_guide(0.6, 0.1) / laminar_cubic_guide(0.3, 0.1)) == \
        pytest.approx(8.0, rel=1e-12)
    # Owen: tau_t/tau with u_t = 0.4, (0.4/0.8)^2 = 0.25 (log), 0.4/0.8 = 0.5 (film)
    assert owen_ratio("log", [0.3, 0.8], 0.4).tolist() == [1.0, 0.25]
    assert float(owen_ratio("parabolic", 0.8, 0.4)) == 0.5
    assert relative_half_width(2.0, 1.5, 2.6) == pytest.approx(0.3, rel=1e-12)


def test_the_laws_in_u_star_and_in_theta_on_synthetic_points(tmp_path):
    """A laminar law Q = 2 (u* - 2)^3 at six u*, 5 % errors, no noise: the power
    law in u* gives alpha = 3 and u_t = 2, and in Theta (proportional to u* for
    the film) the same alpha and Theta_t = c u_t: the optimiser's tolerance,
    1e-3 relative; the log law's alpha_Theta differs (Theta ~ u*^2)."""
    u = np.array([2.25, 2.5, 2.75, 3.0, 3.5, 4.0])
    rows = []
    for profile, fluid, q in (("par", "parabolic", 2.0 * (u - 2.0) ** 3),
                              ("log", "log", 1.5 * (u - 2.0) ** 2)):
        theta = shields_number(fluid, u, 2.65)
        for k in range(len(u)):
            rows.append({"engine": "edmd", "profile": profile, "fluid_profile": fluid,
                         "u_star": u[k], "Q_s": q[k], "Q_s_err": 0.05 * q[k],
                         "Q_s_err_fit": 0.05 * q[k], "excluded": "", "feedback": "momentum",
                         "Theta": theta[k], "Qstar": float(dimensionless_flux(q[k], 1.9, 2.65)),
                         "Qstar_err_fit": float(dimensionless_flux(0.05 * q[k], 1.9, 2.65))})
    laws, fits = law_table(pd.DataFrame(rows))
    par = laws.set_index("profile").loc["par"]
    assert par["alpha"] == pytest.approx(3.0, rel=1e-3)
    assert par["u_t"] == pytest.approx(2.0, rel=1e-3)
    assert par["alpha_Theta"] == pytest.approx(par["alpha"], rel=1e-3)
    c = float(shields_number("parabolic", 1.0, 2.65))
    assert par["Theta_t"] == pytest.approx(c * par["u_t"], rel=1e-3)
    assert par["alpha_lo"] <= 3.0 <= par["alpha_hi"] and par["within_tolerance"]
    log = laws.set_index("profile").loc["log"]
    assert log["alpha"] == pytest.approx(2.0, rel=1e-3)
    assert abs(log["alpha_Theta"] - 2.0) > 0.1  # Q is not a power of Theta - Theta_t here
    assert fits[("edmd", "par")].ok
    # the charts' branches that draw fitted laws: Owen's tau_t/tau from u_t with its
    # band, the law in Theta over the points
    points = pd.DataFrame(rows).assign(ratio=0.5, ratio_err=0.05, counted=True)
    owen = laws[["engine", "profile", "fluid_profile", "u_t", "u_t_lo", "u_t_hi"]]
    pngs = [bed_stress_chart(points, owen, tmp_path / "stress.png")]
    for profile, fluid in (("par", "parabolic"), ("log", "log")):
        g = points[points["profile"] == profile].assign(Qstar_err=lambda f: f["Qstar_err_fit"])
        pngs.append(qstar_chart(g, {"edmd": fits[("edmd", profile)]}, fluid,
                                tmp_path / f"qstar_{profile}.png", imposed=g.iloc[:2]))
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


# -- the shipped sweep ---------------------------------------------------------------
def test_the_shipped_feedback_sweep_plans_both_engines_as_cross_code_pairs():
    """The sweep plans every point on both engines (LIGGGHTS with feedback
    through its library) and 3 beds, each bed a pair, one core a run; its runs
    with feedback are the default sweep's (the same hashes)."""
    runs = plan(load_sweep("feedback"))
    frame = pd.DataFrame([{"engine": r.engine, "profile": r.profile, "u": r.u_star,
                           "seed": r.bed_seed, "feedback": r.scene.fluid.feedback,
                           "pair": r.pair_key, "ranks": r.scene.liggghts.ranks} for r in runs])
    assert set(frame["engine"]) == {"edmd", "liggghts"}
    assert (frame.groupby("pair").size() == 2).all()
    assert (frame.groupby(["engine", "profile", "u"])["seed"].nunique() == 3).all()
    fb = frame[frame["feedback"] == "momentum"]
    assert set(fb["profile"]) == {"log-feedback", "parabolic-feedback"}
    # its laws with feedback are the default sweep's, run for run (feedback.toml)
    default = {(r.engine, r.profile, r.u_star, r.bed_seed): r.hash
               for r in plan(load_sweep("default"))}
    assert {(r.engine, r.profile, r.u_star, r.bed_seed): r.hash for r in runs
            if r.scene.fluid.feedback == "momentum"} == default
    assert set(frame[frame["feedback"] == "none"]["profile"]) == {"log", "parabolic"}
    assert (frame["ranks"] == 1).all()
    # the imposed and the feedback runs start from the same deposited beds, the imposed
    # fluid's relaxed first as in the seed sweep, whose own scenes (and runs) they are
    scenes = {(r.profile, r.bed_seed): r.scene for r in runs if r.engine == "edmd"}
    a, b = scenes[("log", 1)], scenes[("log-feedback", 1)]
    assert (a.grains, a.box, a.bottom) == (b.grains, b.box, b.bottom)
    assert (a.bed.relax, b.bed.relax) == (40.0, 0.0) and dataclasses.replace(a.bed, relax=0.0) == b.bed
    default = {r.hash for r in plan(load_sweep("seed"))}
    imposed = [r for r in runs if r.scene.fluid.feedback == "none"]
    assert len(imposed) == 48 and all(r.hash in default for r in imposed)


# -- the section from a real sweep ------------------------------------------------------
TINY = """
name = "tinyfb"
engines = ["edmd"]
replicas = 2
[set]
box.width = 10.0
bed.n_grains = 40
run.duration = 3.0
run.output_interval = 0.1
grains.mass_model = "sphere"
[profile.log-feedback]
scene = "saltation-log-feedback"
u_star = [0.6, 0.9]
[profile.parabolic-feedback]
scene = "saltation-parabolic-feedback"
u_star = [2.5, 3.5]
[profile.log]
scene = "saltation-log"
u_star = [0.6]
"""
FIGURES = ("feedback_bed_stress.png", "feedback_profiles_log-feedback.png",
           "feedback_profiles_parabolic-feedback.png", "feedback_qstar_log-feedback.png",
           "feedback_qstar_parabolic-feedback.png")


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """10 runs of 3 t0 on a 10 d box (40 grains), 2 beds a point: feedback at two
    u* per profile and the imposed log fluid at one."""
    root = tmp_path_factory.mktemp("fbsweep")
    path = root / "tinyfb.toml"
    path.write_text(TINY)
    out = root / "out"
    proc = subprocess.run(sweep_cmd(path, out), capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out


def _check_figures(out):
    report = (out / "report.md").read_text()
    for png in FIGURES:
        data = (out / "figures" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        assert f"(figures/{png})" in report
    return report


def test_the_section_is_built_from_a_real_edmd_feedback_sweep(tiny_sweep):
    out = tiny_sweep
    report = _check_figures(out)
    assert "## Fluid feedback" in report and "### With and without feedback" in report
    assert report.index("## Flux laws") < report.index("## Fluid feedback") < \
        report.index("## Cross-code validation")
    table = pd.read_csv(out / "feedback.csv")
    fb = table[table["feedback"] == "momentum"]
    assert len(fb) == 4 and len(table) == 5
    for _, r in table.iterrows():
        # the CSV keeps 6 significant digits (float_format %.6g): rel 1e-5
        assert r["rho_p"] == pytest.approx(6 / math.pi, rel=1e-5)  # sphere masses
        assert r["Qstar"] == pytest.approx(r["Q_s"] / (r["rho_p"] * math.sqrt(1.65)), rel=1e-5)
        theta = r["u_star"] ** 2 / 1.65 if r["fluid_profile"] == "log" else \
            2.65 * r["u_star"] / (9 * 1.65)
        assert r["Theta"] == pytest.approx(theta, rel=1e-5)
    # tau_f(bed)/tau of a point: the mean of its runs' summaries (no run of 3 t0
    # is saturated, so all finished runs count alike: 'counted' False)
    plan = json.loads((out / "plan.json").read_text())
    for _, r in fb.iterrows():
        ratios, residuals, errors = [], [], []
        for run in plan["runs"]:
            if (run["profile"], run["u_star"]) == (r["profile"], r["u_star"]):
                summary = json.loads((out / "runs" / run["folder"] / "summary.json").read_text())
                ratios.append(summary["fluid_bed_stress_ratio"])
                residuals.append(summary["fluid_balance"]["residual"])
                errors.append(summary["fluid_balance"]["residual_err"])
        assert len(ratios) == 2 and not r["counted"]
        assert r["ratio"] == pytest.approx(np.mean(ratios), rel=1e-5)
        # the balance of a point: at each height the mean of its runs' residuals,
        # of the three the largest in size, with combine_replicas' error
        means = np.mean(residuals, axis=0)
        k = int(np.argmax(np.abs(means)))
        expected = combine_replicas(np.array(residuals)[:, k], np.array(errors)[:, k])
        assert r["balance"] == pytest.approx(means[k], rel=1e-5, abs=1e-12)
        assert r["balance_err"] == pytest.approx(expected.error, rel=1e-5)
    imposed = table[table["feedback"] == "none"].iloc[0]
    assert math.isnan(imposed["ratio"]) and imposed["profile"] == "log"
    laws = pd.read_csv(out / "feedback_laws.csv")
    assert sorted(laws["profile"]) == ["log", "log-feedback", "parabolic-feedback"]


def test_liggghts_runs_with_the_same_keys_join_the_section(tiny_sweep, tmp_path):
    """The sweep's feedback runs copied as LIGGGHTS runs (plan.json rows and run
    folders, the same beds: cross-code pairs): the section takes both engines,
    with no change to the report's code."""
    out = tmp_path / "out"
    shutil.copytree(tiny_sweep, out)
    plan = json.loads((out / "plan.json").read_text())
    clones = []
    for run in plan["runs"]:
        if not run["profile"].endswith("feedback"):
            continue
        clone = {**run, "engine": "liggghts", "folder": "liggghts-" + run["folder"][5:],
                 "hash": run["hash"][::-1], "point_key": "L" + run["point_key"][1:]}
        shutil.copytree(out / "runs" / run["folder"], out / "runs" / clone["folder"])
        for name in ("params.json", "summary.json"):
            f = out / "runs" / clone["folder"] / name
            data = json.loads(f.read_text())
            data["engine"] = "liggghts"
            f.write_text(json.dumps(data))
        clones.append(clone)
    plan["runs"] += clones
    (out / "plan.json").write_text(json.dumps(plan))
    write_report(out)
    _check_figures(out)
    table = pd.read_csv(out / "feedback.csv")
    assert (table.groupby("engine").size() == pd.Series({"edmd": 5, "liggghts": 4})).all()
    laws = pd.read_csv(out / "feedback_laws.csv")
    assert set(laws[laws["engine"] == "liggghts"]["profile"]) == {"log-feedback",
                                                                  "parabolic-feedback"}
    pairs = pd.read_csv(out / "crosscode.csv")
    fb_pairs = pairs[pairs["profile"].str.endswith("feedback")]
    assert len(fb_pairs) == 4 and fb_pairs["same_bed"].all()
