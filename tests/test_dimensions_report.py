"""The report's '2D against 3D' section (pycoupling.report.dimensions_report)
on known numbers, and the shipped sweep `3d` that feeds it."""
import json
import math

import pandas as pd
import pytest

from pycoupling.report.dimensions_report import (compare_dimensions, dimension_section,
                                                 pooled)
from pycoupling.results import write_params


def test_pooled_runs_keep_the_larger_of_error_and_scatter():
    assert pooled([2.0], [0.1]) == (2.0, 0.1)
    # error bars of 0.1 (propagated: 0.1/sqrt(2) = 0.0707) but a scatter of 1:
    # std 0.707 / sqrt(2) = 0.5
    mean, err = pooled([1.0, 2.0], [0.1, 0.1])
    assert mean == 1.5 and err == pytest.approx(0.5, rel=1e-12)
    mean, err = pooled([1.0, 1.01], [0.3, 0.4])  # error bars dominate: 0.5 / 2
    assert err == pytest.approx(0.25, rel=1e-12)


def runs_frame():
    rows = [("edmd", 2, 0.4, 1.0, 0.1), ("edmd", 3, 0.4, 1.3, 0.2),
            ("liggghts", 2, 0.4, 2.0, 0.1), ("liggghts", 3, 0.4, 2.1, 0.1),
            ("liggghts", 3, 0.6, 5.0, 0.5)]  # no 2D run at 0.6: no pair
    return pd.DataFrame([{"engine": e, "dimensions": dim, "u_star": u, "Q_s": q, "Q_s_err": s,
                          "fluid_profile": "log", "saturated": True, "y_s": 7.9 + dim / 100,
                          "wall_time_s": 10.0 * dim, "state": "done",
                          "folder": f"{e}-{dim}-{u}"} for e, dim, u, q, s in rows])


def test_compare_dimensions_pairs_each_point_and_gives_the_ratio_and_sigma():
    table = compare_dimensions(runs_frame())
    assert list(table["engine"]) == ["edmd", "liggghts"] and list(table["u_star"]) == [0.4, 0.4]
    e, lg = table.iloc[0], table.iloc[1]
    assert e["ratio"] == pytest.approx(1.3)
    assert e["ratio_err"] == pytest.approx(1.3 * math.hypot(0.1 / 1.0, 0.2 / 1.3))
    assert e["z"] == pytest.approx(0.3 / math.hypot(0.1, 0.2)) and not e["differ"]
    assert lg["z"] == pytest.approx(0.1 / math.hypot(0.1, 0.1))
    assert e["y_s_2d"] == pytest.approx(7.92) and e["y_s_3d"] == pytest.approx(7.93)
    assert e["wall_time_3d_s"] == 30.0 and e["n_2d"] == 1
    far = runs_frame()
    far.loc[1, "Q_s"] = 2.0  # 1 / 0.224 = 4.5 sigma
    assert bool(compare_dimensions(far).iloc[0]["differ"]) is True


def test_dimension_section_reads_the_run_folders(tmp_path):
    frame = runs_frame()
    for _, r in frame.iterrows():
        folder = tmp_path / "runs" / r["folder"]
        folder.mkdir(parents=True)
        write_params(folder, {"scene": {"box": {"dimensions": int(r["dimensions"])}}})
        key = "bed_surface" if r["engine"] == "liggghts" else "bed_surface_height"
        (folder / "summary.json").write_text(json.dumps({key: r["y_s"]}))
    lines = dimension_section(tmp_path, frame.drop(columns=["dimensions", "y_s"]))
    assert lines[0] == "## 2D against 3D"
    text = "\n".join(lines)
    assert "- liggghts, 3D: 60 s for 2 runs (30 s a run)" in text
    csv = pd.read_csv(tmp_path / "dimensions.csv")
    assert len(csv) == 2 and csv["y_s_3d"].iloc[1] == pytest.approx(7.93)
    # the chart of both dimensions, linked from the section, is a PNG
    assert "(figures/dimensions.png)" in text
    assert (tmp_path / "figures" / "dimensions.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a sweep of one dimension has no such section
    flat = frame[frame["dimensions"] == 2].drop(columns=["dimensions", "y_s"])
    for f in flat["folder"]:  # params.json without box.dimensions: 2D
        write_params(tmp_path / "runs" / f, {"scene": {"box": {}}})
    assert dimension_section(tmp_path, flat) == []


def test_the_3d_sweep_plans_a_flux_law_in_3d_and_quasi_2d_beds_of_the_same_depth():
    from pycoupling.sweep import plan
    from pycoupling.sweepfile import load_sweep, shipped_sweeps

    assert "3d" in shipped_sweeps()
    spec = load_sweep("3d")
    # a law needs two saturated beds a point: 3 beds, continued (3d.toml)
    assert spec.replicas == 3 and spec.continuation.max_duration >= 240
    runs = plan(spec)
    # 2 engines x 2 dimensions x 5 u* x 3 beds
    assert len(runs) == 60 and {r.engine for r in runs} == {"edmd", "liggghts"}
    assert {r.bed_seed for r in runs} == {1, 2, 3}
    three = [r for r in runs if r.scene.is_3d]
    two = [r for r in runs if not r.scene.is_3d]
    assert len(three) == len(two) == 30
    assert {r.u_star for r in three} == {r.u_star for r in two}
    for r in two:  # sphere dynamics in both
        assert r.scene.mass_exponent == 3 and r.scene.inertia_factor == 0.4
    assert {(r.scene.width, r.scene.depth) for r in three} == {(20.0, 10.0)}
    assert {(r.scene.width, r.scene.bed.n_grains) for r in two} == {(100.0, 750)}
    keys = pd.Series([r.pair_key for r in runs]).value_counts()
    assert (keys == 2).all()  # every point a cross-code pair, in each dimension


def test_3d_runs_count_as_spheres_in_the_dimensionless_fluxes():
    """A 3D run's grains are spheres whatever grains.mass_model says (Scene.mass_exponent),
    so its Q* takes the sphere's mass pi/6 rho_p d^3; a 2D profile of disks keeps the
    disk's pi/4 rho_p d^3 (a slab one d thick) beside it in the same sweep."""
    from analysis.dimensionless import FLUIDS, flux_factor
    from pycoupling.report.runs import _mass_model
    from pycoupling.report.sweep_report import _point_table

    assert _mass_model({"scene": {"box": {"dimensions": 3},
                                  "grains": {"mass_model": "disk"}}}) == "sphere"
    assert _mass_model({"scene": {"box": {"dimensions": 2},
                                  "grains": {"mass_model": "disk"}}}) == "disk"
    assert _mass_model({}) == ""
    keys = {"fluid_profile": "log", "u_star": 0.5, "n_replicas": 2, "n_runs": 2,
            "excluded": ""}
    points = pd.DataFrame([{"engine": "edmd", "profile": p, "Q_s": 1.0, "Q_s_err": 0.1,
                            **keys} for p in ("log2d", "log3d")])
    sat = pd.DataFrame([{"engine": "edmd", "profile": p, "fluid_profile": "log",
                         "u_star": 0.5, "state": "done", "saturated": True, "mass_model": m}
                        for p, m in (("log2d", "disk"), ("log2d", "disk"),
                                     ("log3d", "sphere"), ("log3d", "sphere"))])
    table = _point_table(points, sat).set_index("profile")
    air = FLUIDS[0]
    assert table.loc["log2d", f"Qstar_{air.name}"] == pytest.approx(flux_factor(air, "disk"))
    assert table.loc["log3d", f"Qstar_{air.name}"] == pytest.approx(flux_factor(air, "sphere"))
