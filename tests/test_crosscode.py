"""Cross-code validation (issue 10, parts 1 to 4): edmd.match in ordinary runs,
LIGGGHTS' short contacts in the bed decks, the [study.matched] and
[study.hard_limit] studies of a sweep, the pure estimators of the verdict
(analysis.crosscode) and the report section 'Why the engines differ'."""
import json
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
