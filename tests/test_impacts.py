"""Binary impacts (pycoupling collide): the event-driven engine against
Walton's rule, LIGGGHTS against its set restitution and Coulomb's limit,
the matched parameters, bad input, and the pure pieces (deck, dump, fit)."""
from __future__ import annotations

import math
import shutil
import tomllib

import numpy as np
import pandas as pd
import pytest

from analysis.impacts import (coulomb_beta, fit_walton, impact_chart, sliding_threshold,
                              walton_beta)
from pycoupling import impacts as imp
from pycoupling.cli import main
from pycoupling.liggghts.units import beta_of_restitution
from pycoupling.matching import apply_match, load_match
from pycoupling.scene import SceneError, load_scene

has_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None,
                                  reason="the liggghts binary is not installed")


def _scene(*sets):
    return load_scene("saltation-log", list(sets))


# -- event-driven engine ------------------------------------------------------------
@pytest.mark.parametrize("mass_model,q", [("disk", 0.5), ("sphere", 0.4)])
@pytest.mark.parametrize("r,mu,beta0", [(0.8, 0.5, 0.35), (0.6, 0.2, -0.3)])
def test_edmd_reproduces_walton_exactly(mass_model, q, r, mu, beta0):
    """The engine's own event loop applies the rule of MODEL.md: e_n = r and
    beta = min(beta0, -1 + mu (1 + r)(1 + 1/q)/tan psi) to round-off (1e-12:
    positions of order 5 d, speeds up to 10, a dozen operations)."""
    scene = _scene(f"grains.mass_model={mass_model}", f"grains.restitution={r}",
                   f"grains.friction={mu}", f"grains.beta0={beta0}")
    frame = imp.edmd_impacts(scene, imp.impact_series())
    assert len(frame) == 2 * 3 * len(imp.DEFAULT_TAN_PSI)
    np.testing.assert_allclose(frame["e_n"], r, rtol=1e-12)
    oblique = frame[frame["tan_psi"] > 0]
    expected = walton_beta(oblique["tan_psi"].to_numpy(), r, mu, beta0, q)
    np.testing.assert_allclose(oblique["beta"], expected, rtol=0, atol=1e-12)
    # both branches are exercised: sticking below the threshold, sliding above
    threshold = sliding_threshold(r, mu, beta0, q)
    assert (oblique["tan_psi"] < threshold).sum() >= 3
    assert (oblique["tan_psi"] > threshold).sum() >= 3
    assert np.all(frame["contact_time"] == 0) and np.all(frame["max_overlap"] == 0)
    assert frame["contact_ended"].all() and (frame["q"] == q).all()


def test_edmd_spin_follows_the_tangential_impulse():
    """Against a fixed grain the spin after is w = -P_t / (q m a) with
    P_t = -m q/(1+q) (1 + beta) g_t, i.e. w = (1 + beta) g_t / ((1 + q) a)
    (MODEL.md, m = 1, a = 1/2): checks the sign convention of the spin."""
    scene = _scene("grains.mass_model=sphere")
    frame = imp.edmd_impacts(scene, imp.impact_series(targets=["fixed"]))
    oblique = frame[frame["tan_psi"] > 0]
    expected = (1 + oblique["beta"]) * oblique["g_t"] / (1.4 * 0.5)
    np.testing.assert_allclose(oblique["spin_after"], expected, rtol=1e-12)


def test_match_gives_edmd_the_shipped_values():
    """edmd.match = 'liggghts' runs Walton's rule with the shipped fit."""
    walton = load_match("liggghts")["walton"]
    scene = _scene("grains.mass_model=sphere", "edmd.match=liggghts")
    frame = imp.edmd_impacts(scene, imp.impact_series(speeds=[1.0]))
    np.testing.assert_allclose(frame["e_n"], walton["restitution"], rtol=1e-12)
    oblique = frame[frame["tan_psi"] > 0]
    expected = walton_beta(oblique["tan_psi"].to_numpy(), walton["restitution"],
                           walton["friction"], walton["beta0"], 0.4)
    np.testing.assert_allclose(oblique["beta"], expected, atol=1e-12)
    resolved = apply_match(scene)
    assert resolved.edmd.match == "none" and resolved.grains.beta0 == walton["beta0"]
    assert apply_match(_scene()) == _scene()


@pytest.mark.parametrize("sets,key", [(["grains.friction=0.4"], "grains.friction"),
                                      (["liggghts.t_contact=0.02"], "liggghts.t_contact"),
                                      ([], "grains.mass_model")])
def test_match_refuses_scenes_it_was_not_fitted_for(sets, key):
    base = [] if key == "grains.mass_model" else ["grains.mass_model=sphere"]
    scene = _scene(*(base + sets + ["edmd.match=liggghts"]))
    with pytest.raises(SceneError, match=key):
        apply_match(scene)


def test_shipped_match_is_a_fit_of_its_source():
    """The shipped file records the command that made it, and its settings are
    those of the default sweep (grains of saltation-log, default contact)."""
    match = load_match("liggghts")
    assert match["command"].startswith("pycoupling collide ")
    assert "--fit" in match["command"] and "--engine liggghts" in match["command"]
    scene = _scene("grains.mass_model=sphere")
    for key, value in match["source"].items():
        table, name = key.split(".")
        assert getattr(getattr(scene, table), name) == value
    w = match["walton"]
    assert 0 < w["restitution"] <= 1 and w["friction"] > 0 and -1 <= w["beta0"] <= 1


# -- bad input ------------------------------------------------------------------------
@pytest.mark.parametrize("speeds,tan_psi,targets,text", [
    ([0.0], [0.0], ["grain"], "speed = 0.0"),
    ([-1.0], [0.0], ["grain"], "speed = -1.0"),
    ([math.nan], [0.0], ["grain"], "speed = nan"),
    ([1.0], [-0.5], ["grain"], r"\[0, 90\) degrees"),
    ([1.0], [math.inf], ["grain"], r"psi = 90.0 degrees"),
    ([1.0], [0.0], ["wall"], "target = 'wall'"),
])
def test_bad_impacts_are_refused(speeds, tan_psi, targets, text):
    with pytest.raises(imp.ImpactInputError, match=text):
        imp.impact_series(speeds, tan_psi, targets)


@pytest.mark.parametrize("args,text", [
    (["--engine", "edmd", "--speeds", "0"], "speed = 0.0"),
    (["--engine", "edmd", "--speeds", "1,-2"], "speed = -2.0"),
    (["--engine", "edmd", "--tan-psi", "0,-1"], "psi = -45.0 degrees"),
    (["--engine", "edmd", "--tan-psi", "x"], "expected numbers"),
    (["--engine", "edmd", "--fit", "walton"], "--engine liggghts"),
    (["--engine", "liggghts", "--speeds", "100"], "too fast"),
    (["--engine", "liggghts", "--fit", "walton", "--speeds", "0.1"], "at speed 1"),
    (["--engine", "edmd", "--set", "edmd.match=liggghts"], "grains.mass_model"),
    (["--engine", "edmd", "--set", "edmd.match=other"], "edmd.match"),
    (["--engine", "edmd", "--compare", "/nonexistent/collisions.csv"], "--compare"),
])
def test_cli_bad_input_exits_2_before_running(tmp_path, capsys, args, text):
    out = tmp_path / "out"
    assert main(["collide", "saltation-log", "--out", str(out)] + args) == 2
    assert text in capsys.readouterr().err
    assert not out.exists()


def test_cli_unknown_engine_exits_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["collide", "saltation-log", "--engine", "lammps", "--out", str(tmp_path / "o")])
    assert info.value.code == 2
    assert "invalid choice: 'lammps'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_edmd_writes_table_chart_summary(tmp_path):
    out = tmp_path / "edmd"
    assert main(["collide", "saltation-log", "--engine", "edmd", "--out", str(out),
                 "--speeds", "1", "--tan-psi", "0,1,5"]) == 0
    frame = pd.read_csv(out / "collisions.csv")
    for column in ("target", "speed", "tan_psi", "e_n", "beta", "contact_time",
                   "max_overlap", "contact_ended"):
        assert column in frame
    assert sorted(frame["target"].unique()) == ["fixed", "grain"] and len(frame) == 6
    assert (out / "collisions.png").stat().st_size > 10_000
    assert (out / "summary.json").exists()


# -- pure pieces ------------------------------------------------------------------------
def test_impact_deck_pairs_touch_at_the_set_time():
    """Every pair of the deck, moved on freely, is exactly in contact (centres
    one d apart along x) half a step after CONTACT_STEP, and no two pairs
    come within reach of each other during the run."""
    scene = _scene()
    impacts = imp.impact_series()
    deck = imp.build_impact_deck(scene, impacts)
    data = deck.files["impacts.data"].split("\n\nAtoms\n\n")[1]
    atoms_text, vel_text = data.split("\n\nVelocities\n\n")
    atoms = np.loadtxt(atoms_text.splitlines())
    vels = np.loadtxt(vel_text.strip().splitlines())
    d, v0 = deck.units.length_m, deck.units.velocity_m_s
    pos = atoms[:, [4, 6]] / d
    vel = vels[:, [1, 3]] / v0
    t = deck.t_contact_start
    assert t == pytest.approx((imp.CONTACT_STEP + 0.5) * deck.dt_s / deck.units.time_s)
    at_contact = pos + vel * t
    sep = at_contact[0::2] - at_contact[1::2]
    np.testing.assert_allclose(sep[:, 0], 1.0, atol=1e-12)
    np.testing.assert_allclose(sep[:, 1], 0.0, atol=1e-12)
    # before contact the pair approaches along the impact normal at -|g| cos psi
    g = vel[0::2] - vel[1::2]
    np.testing.assert_allclose(g[:, 0], [i.g_n for i in impacts], rtol=1e-12)
    np.testing.assert_allclose(g[:, 1], [i.g_t for i in impacts], rtol=1e-12)
    assert (atoms[1::2, 1] == 2).sum() == sum(i.target == "fixed" for i in impacts)
    run_time = deck.steps * deck.dt_s / deck.units.time_s
    reach = max(i.speed for i in impacts) * run_time
    assert deck.spacing > 1.0 + 2.0 * reach
    assert "in.impacts" in deck.files and "dump" in deck.files["in.impacts"]


@pytest.mark.parametrize("t_contact,line", [(0.01, None), (0.0025, "hard_particles  yes"),
                                            (0.3, "soft_particles  yes")])
def test_impact_deck_allows_the_contact_stiffness(t_contact, line):
    """LIGGGHTS refuses Y > 1 GPa or < 5 MPa in SI units unless told (the
    short contacts of the hard-limit study, and very soft grains)."""
    deck = imp.build_impact_deck(_scene(f"liggghts.t_contact={t_contact}"),
                                 imp.impact_series(speeds=[1.0], tan_psi=[0.0]))
    text = deck.files["in.impacts"]
    if line is None:
        assert "hard_particles" not in text and "soft_particles" not in text
    else:
        assert line in text


def _fake_dump(path, steps, rows):
    with open(path, "w") as f:
        for step, atoms in zip(steps, rows):
            f.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{len(atoms)}\n"
                    "ITEM: BOX BOUNDS mm ff mm\n0 1\n0 1\n0 1\n"
                    "ITEM: ATOMS id type x z vx vz omegay\n")
            for a in atoms:
                f.write(" ".join(repr(float(v)) for v in a) + "\n")


def test_dump_reader_and_unfinished_contact_flag(tmp_path):
    """A contact that is still on at the last dumped step is reported as not
    ended, with no e_n or beta; a finished one gets its interpolated duration."""
    scene = _scene()
    impacts = [imp.Impact("fixed", 1.0, 0.0), imp.Impact("fixed", 1.0, 0.0)]
    deck = imp.build_impact_deck(scene, impacts)
    u = deck.units
    dt = deck.dt_s / u.time_s
    steps = np.arange(6)
    rows = []
    for s in steps:
        t = s * dt
        # pair 1: the overlap (linear between samples) crosses 0 at 1.5 dt and 3.5 dt
        ov1 = 1e-3 * (1.0 - abs(t - 2.5 * dt) / dt)
        # pair 2: overlap 1e-3 from step 2 to the end
        ov2 = 1e-3 if s >= 2 else -1e-3
        rows.append([(1, 1, (10.0 + 1.0 - ov1) * u.length_m, 0.0, 0.5 * u.velocity_m_s, 0, 0),
                     (2, 2, 10.0 * u.length_m, 0.0, 0.0, 0.0, 0.0),
                     (3, 1, (20.0 + 1.0 - ov2) * u.length_m, 0.0, -1.0 * u.velocity_m_s, 0, 0),
                     (4, 2, 20.0 * u.length_m, 0.0, 0.0, 0.0, 0.0)])
    _fake_dump(tmp_path / "d.dump", steps, rows)
    read_steps, columns = imp.read_impact_dump(tmp_path / "d.dump")
    assert list(read_steps) == list(steps) and columns["x"].shape == (6, 4)
    frame = imp.measure_liggghts_impacts(deck, impacts, read_steps, columns)
    done, open_ = frame.iloc[0], frame.iloc[1]
    assert done["contact_ended"] and done["e_n"] == pytest.approx(0.5)
    assert done["contact_time"] == pytest.approx(2.0 * dt)
    assert done["max_overlap"] == pytest.approx(0.5e-3)
    assert not open_["contact_ended"]
    assert math.isnan(open_["e_n"]) and math.isnan(open_["contact_time"])


def test_fit_recovers_walton_parameters():
    """Impacts that follow Walton's rule exactly give back its (r, mu, beta0)."""
    tan_psi = np.array(imp.DEFAULT_TAN_PSI)
    r, mu, beta0, q = 0.7, 0.4, 0.2, 0.4
    beta = np.where(tan_psi > 0, walton_beta(tan_psi, r, mu, beta0, q), np.nan)
    frame = pd.DataFrame({"speed": 1.0, "tan_psi": tan_psi, "e_n": r, "beta": beta,
                          "contact_ended": True})
    fit = fit_walton(frame, q)
    assert fit.restitution == pytest.approx(r, abs=1e-12)
    assert fit.friction == pytest.approx(mu, rel=1e-6)
    assert fit.beta0 == pytest.approx(beta0, abs=1e-6)
    assert fit.rms < 1e-8 and fit.n == len(tan_psi) - 1


def test_chart_draws_any_engines(tmp_path):
    frame = imp.edmd_impacts(_scene(), imp.impact_series(speeds=[1.0]))
    both = pd.concat([frame, frame.assign(engine="liggghts"),
                      frame.assign(engine="other", contact_ended=False)])
    rules = {"scene": {"r": 0.8, "mu": 0.5, "beta0": 0.35, "q": 0.5}}
    path = impact_chart(both, tmp_path / "c.png", rules, "test")
    assert path.stat().st_size > 10_000


# -- LIGGGHTS -----------------------------------------------------------------------------
def _tolerance_e_n(r: float, dt_over_tc: float) -> float:
    # The dashpot acts on velocities half a step old: a first-order error in the
    # dissipation, of size ~ b dt/t_c with b LIGGGHTS' damping ratio (measured
    # 1.1 b dt/t_c for r = 0.2 to 0.8); the elastic force's error is second order
    # (measured (dt/t_c)^2 at r = 0.95).  Twice both.
    return 2.0 * (beta_of_restitution(r) * dt_over_tc + dt_over_tc ** 2)


@pytest.mark.liggghts
@has_liggghts
@pytest.mark.parametrize("r,fraction", [(0.8, 0.05), (0.5, 0.05), (0.8, 0.01)])
def test_liggghts_head_on_restitution_is_the_set_one(tmp_path, r, fraction):
    """LIGGGHTS' damping is calibrated for r (pycoupling.liggghts.units): the
    head-on e_n of a pair and of a grain on a fixed grain, at 0.1, 1 and
    10 sqrt(g d), is r within the time step's error."""
    scene = _scene(f"grains.restitution={r}", f"liggghts.timestep_fraction={fraction}")
    frame, meta = imp.liggghts_impacts(scene, imp.impact_series(tan_psi=[0.0]), tmp_path)
    assert len(frame) == 6 and frame["contact_ended"].all()
    assert np.abs(frame["e_n"] - r).max() <= _tolerance_e_n(r, fraction)
    # no tangential response to a head-on impact
    assert np.abs(frame["g_t_after"]).max() < 1e-9 and np.abs(frame["spin_after"]).max() < 1e-9
    # Hertz: the contact lasts t_contact at contact_velocity = 1 for a pair
    # (calibrated to the reduced ODE; resolved to dt/20 by the interpolation)
    pair_1 = frame[(frame["target"] == "grain") & (frame["speed"] == 1.0)].iloc[0]
    assert pair_1["contact_time"] == pytest.approx(scene.liggghts.t_contact, rel=fraction)


@pytest.mark.liggghts
@has_liggghts
def test_liggghts_sliding_follows_coulombs_limit(tmp_path):
    """Above the sticking range (tan psi >= 5, twice Walton's threshold), the
    contact point slides throughout and 1 + beta = mu (1 + e_n)(1 + 1/q)/tan psi
    with LIGGGHTS' spheres' q = 2/5 and the measured e_n."""
    scene = _scene()
    impacts = imp.impact_series(tan_psi=[5.0, 8.0, 12.5, 20.0])
    frame, _ = imp.liggghts_impacts(scene, impacts, tmp_path)
    assert frame["contact_ended"].all()
    coulomb = coulomb_beta(frame["tan_psi"], frame["e_n"], scene.grains.friction, 0.4)
    # Tolerance on 1 + beta, relative: LIGGGHTS caps friction with |F_n|, the
    # attractive end of the dashpot included: 0.9 % more impulse than the net at
    # r = 0.8 (the reduced Hertz ODE of units.py); the line of centres turns by
    # normal_rotation during the contact and the lever arm is a - overlap/2 (first
    # order in both); the time step adds 0.2 dt/t_c (as for e_n, doubled).
    tolerance = (1 + coulomb) * (0.009 + frame["normal_rotation"].abs() + frame["max_overlap"]
                                 + 0.2 * scene.liggghts.timestep_fraction)
    assert np.all(np.abs(frame["beta"] - coulomb) <= tolerance)
    # a q of 1/2 (disks) would be 14 % off 1 + beta at low speed: the test can tell
    slow = frame["speed"] <= 1.0
    wrong_q = coulomb_beta(frame["tan_psi"], frame["e_n"], scene.grains.friction, 0.5)
    assert np.all(np.abs(frame["beta"] - wrong_q)[slow] > tolerance[slow])


@pytest.mark.liggghts
@has_liggghts
def test_liggghts_unfinished_contact_is_flagged_not_a_number(tmp_path, monkeypatch):
    """A run too short for its contacts reports them as not ended (no e_n, beta)."""
    monkeypatch.setattr(imp, "RUN_MARGIN", 0.3)
    out = tmp_path / "short"
    assert main(["collide", "saltation-log", "--engine", "liggghts", "--out", str(out),
                 "--speeds", "1", "--tan-psi", "0,2"]) == 0
    frame = pd.read_csv(out / "collisions.csv")
    assert not frame["contact_ended"].any()
    assert frame["e_n"].isna().all() and frame["beta"].isna().all()
    assert frame["contact_time"].isna().all() and (frame["max_overlap"] > 0).all()


@pytest.mark.liggghts
@has_liggghts
def test_liggghts_collide_with_walton_fit(tmp_path):
    """collide --fit walton writes a match file that pycoupling.matching can read,
    whose fit reproduces LIGGGHTS' sliding branch (mu within 15 % of the set
    friction: the fitted slope absorbs the drop of e_n at grazing angles)."""
    out = tmp_path / "fit"
    assert main(["collide", "saltation-log", "--engine", "liggghts", "--out", str(out),
                 "--speeds", "1", "--tan-psi", "0,0.5,1,2,3,5,10,20", "--fit", "walton"]) == 0
    match = tomllib.loads((out / "match.toml").read_text())
    assert match["source"]["grains.friction"] == 0.5
    assert match["walton"]["friction"] == pytest.approx(0.5, rel=0.15)
    assert match["walton"]["restitution"] == pytest.approx(0.8, abs=_tolerance_e_n(0.8, 0.05))
    assert "--fit walton" in match["command"]
