"""Grain statistics: synthetic snapshot sequences with known answers, then one
tiny real run per engine."""
import math
import shutil

import numpy as np
import pytest

from analysis.grain_stats import (CREEP, REST, SALTATION, GrainStatistics, NotComputedError,
                                  bounded_spells, segregation_index, size_classes, spells,
                                  transport_modes, velocity_pdf, waiting_times)
from pycoupling.snapshots import Snapshot

WIDTH = 10.0


def snaps(t, y, vx, vy, d=None, fixed=None):
    """Snapshots from (T, N) arrays; one fixed bottom grain is appended."""
    t = np.asarray(t, float)
    y, vx, vy = (np.atleast_2d(np.asarray(a, float)) for a in (y, vx, vy))
    n = y.shape[1]
    d = np.ones(n) if d is None else np.asarray(d, float)
    out = []
    for k, tk in enumerate(t):
        out.append(Snapshot(float(tk), np.append(np.linspace(0.5, WIDTH - 0.5, n), 5.0),
                            np.append(y[k], 0.25), np.append(vx[k], 0.0), np.append(vy[k], 0.0),
                            np.zeros(n + 1), np.append(d, 1.0),
                            np.append(np.zeros(n, bool), True)))
    return out


def test_reading_before_computing_is_an_error():
    g = GrainStatistics()
    with pytest.raises(NotComputedError):
        g.mode_shares
    with pytest.raises(NotComputedError):
        g.summary_row()


def test_spells_and_bounded_spells():
    assert spells(np.array([1, 1, 0, 1, 0, 0, 1], bool)) == [(0, 2), (3, 4), (6, 7)]
    assert spells(np.zeros(3, bool)) == []
    t = np.arange(7) * 0.5
    # only the middle True spell (index 3) has False on both sides
    assert bounded_spells(t, np.array([1, 1, 0, 1, 0, 0, 1], bool)).tolist() == [0.5]
    # uneven times: between midpoints (0.75 and 2.5) around the snapshots at t = 1 and 2
    t2 = np.array([0.0, 0.5, 1.0, 2.0, 3.0])
    assert bounded_spells(t2, np.array([0, 0, 1, 1, 0], bool)).tolist() == [1.75]


def test_periodic_hopper_gives_its_rest_time():
    """A grain that hops for 1 t0 (2 snapshots) then rests for 2 t0 (4
    snapshots), at a 0.5 t0 interval: every complete rest is 2 t0, every
    complete hop 1 t0; a second grain hops with rests of 1.5 t0."""
    dt, n = 0.5, 60
    t = np.arange(n) * dt
    k = np.arange(n)
    move_a = (k % 6) < 2          # period 6 snapshots: 2 moving, 4 resting
    move_b = (k % 5) >= 3         # period 5: 3 resting, 2 moving
    vx = np.column_stack([np.where(move_a, 1.0, 0.0), np.where(move_b, 1.0, 0.0)])
    y = np.full((n, 2), 5.0)
    g = GrainStatistics(bed_surface="run").compute(snaps(t, y, vx, 0 * vx), WIDTH, 4.0)
    w = g.waiting_times
    n_a = (n // 6) - 1 + (1 if n % 6 > 2 else 0)   # rests of A followed by a hop
    assert np.count_nonzero(np.isclose(w, 2.0)) == n_a
    assert np.count_nonzero(np.isclose(w, 1.5)) == (n // 5) - 1 + 0  # the first rest starts at t=0
    assert set(np.round(w, 12)) == {2.0, 1.5}
    assert set(np.round(g.hop_durations, 12)) == {1.0}
    assert g.snapshot_interval == dt
    # t_min leaves out the rests that start before it
    late = GrainStatistics(bed_surface="run").compute(snaps(t, y, vx, 0 * vx), WIDTH, 4.0,
                                                      t_min=15.0)
    assert len(late.waiting_times) < len(w) and set(np.round(late.waiting_times, 12)) <= {2.0, 1.5}


def test_gaussian_velocities_give_the_right_pdf_and_moments():
    """All grains moving with v_x ~ N(3, 0.5), v_y ~ N(0, 0.4): the PDF has unit
    area, its moments and the sample moments are those of the Gaussians.
    n = 200000 samples: the mean is known to sigma / sqrt(n) = 0.0011, the
    standard deviation to sigma / sqrt(2 n) = 0.0008, the skewness to
    sqrt(6 / n) = 0.0055, the excess kurtosis to sqrt(24 / n) = 0.011; the
    tolerances are 5 of those.  Bins of 0.05 widen the histogram's variance by
    w^2 / 12 (Sheppard), 2e-4, inside the tolerance on the std."""
    rng = np.random.default_rng(3)
    T, N = 400, 500
    vx = rng.normal(3.0, 0.5, (T, N))
    vy = rng.normal(0.0, 0.4, (T, N))
    y = np.full((T, N), 5.0)
    g = GrainStatistics(bed_surface="run", bin_width=0.05).compute(
        snaps(np.arange(T) * 0.5, y, vx, vy), WIDTH, 4.0)
    mom = g.velocity_moments.set_index("component")
    n = T * N
    for c, mu, sigma in (("vx", 3.0, 0.5), ("vy", 0.0, 0.4)):
        assert mom.loc[c, "n"] == n
        assert abs(mom.loc[c, "mean"] - mu) < 5 * sigma / math.sqrt(n)
        assert abs(mom.loc[c, "std"] - sigma) < 5 * sigma / math.sqrt(2 * n)
        assert abs(mom.loc[c, "skewness"]) < 5 * math.sqrt(6 / n)
        assert abs(mom.loc[c, "kurtosis"]) < 5 * math.sqrt(24 / n)
        pdf = g.velocity_pdf[c]
        width = pdf["hi"] - pdf["lo"]
        assert np.sum(pdf["density"] * width) == pytest.approx(1.0, abs=1e-12)
        mean_h = np.sum(pdf["center"] * pdf["density"] * width)
        var_h = np.sum((pdf["center"] - mean_h) ** 2 * pdf["density"] * width)
        assert abs(mean_h - mu) < 5 * sigma / math.sqrt(n)
        assert abs(math.sqrt(var_h) - sigma) < 5 * sigma / math.sqrt(2 * n) + 0.05 ** 2 / 12 / sigma
        # the peak bin against the Gaussian density, within 5 Poisson errors
        peak = pdf.iloc[int(np.argmin(np.abs(pdf["center"] - mu)))]
        expect = math.exp(-0.5 * ((peak["center"] - mu) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
        assert abs(peak["density"] - expect) < 5 * peak["density_err"] + 1e-3 * expect
    assert g.mode_shares["rest"] == 0.0


def test_velocity_pdf_bins_are_aligned_and_slow_grains_left_out():
    pdf = velocity_pdf(np.array([0.05, 0.12, 0.31]), 0.1)
    assert np.allclose(pdf["lo"], [0.0, 0.1, 0.2, 0.3])
    assert pdf["count"].tolist() == [1, 1, 0, 1]
    # speeds at or below the threshold are not moving and not in the PDF
    vx = np.array([[0.05, 0.5, 1.0]])
    g = GrainStatistics(bed_surface="run").compute(snaps([0.0], np.full((1, 3), 5.0), vx,
                                                         0 * vx), WIDTH, 4.0)
    assert g.velocity_moments.set_index("component").loc["vx", "n"] == 2


def test_mean_heights_per_size_class_and_segregation_index():
    """Small grains (d 0.8) centred at y = 1, 2, 3, large ones (d 1.2) at 4, 5, 6:
    mean heights 2 and 5, S = 2 (5 - 2) / (5 + 2); heights above y_s = 1.5."""
    d = np.array([0.8, 0.8, 0.8, 1.2, 1.2, 1.2])
    y = np.array([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]] * 3)
    g = GrainStatistics(bed_surface="run").compute(snaps([0.0, 1.0, 2.0], y, 0 * y, 0 * y, d),
                                                   WIDTH, 1.5)
    seg = g.segregation.set_index("size_class")
    assert seg.loc["small", "mean_y"] == pytest.approx(2.0)
    assert seg.loc["large", "mean_y"] == pytest.approx(5.0)
    assert seg.loc["small", "mean_h"] == pytest.approx(0.5)
    assert seg.loc["large", "mean_h"] == pytest.approx(3.5)
    assert seg.loc["all", "mean_y"] == pytest.approx(3.5)
    assert g.segregation_index == pytest.approx(6.0 / 7.0)
    assert g.initial_segregation_index == pytest.approx(6.0 / 7.0)
    # reversed: small on top gives the opposite sign; one size gives no index
    assert segregation_index(y[0][::-1], size_classes(d)) == pytest.approx(-6.0 / 7.0)
    assert list(size_classes(np.ones(4))) == ["all"] * 4
    assert math.isnan(segregation_index(y[0], size_classes(np.ones(6))))


def test_mode_shares_on_a_constructed_case():
    """Four mobile grains at y_s = 4 over 5 snapshots (threshold h > 2):
    A rests throughout; B moves low (h = 0.5) at snapshots 1-2: creep;
    C moves at 1-3 and rises to h = 3 at snapshot 2: saltation for the whole
    hop; D moves at 3 only, low, then at 4, high: one hop, saltation."""
    moving = np.array([[0, 0, 0, 0],
                       [0, 1, 1, 0],
                       [0, 1, 1, 0],
                       [0, 0, 1, 1],
                       [0, 0, 0, 1]], bool)
    h = np.full(moving.shape, 0.5)
    h[2, 2] = 3.0
    h[4, 3] = 2.5
    expect = np.array([[REST, REST, REST, REST],
                       [REST, CREEP, SALTATION, REST],
                       [REST, CREEP, SALTATION, REST],
                       [REST, REST, SALTATION, SALTATION],
                       [REST, REST, REST, SALTATION]])
    assert (transport_modes(moving, h, 2.0) == expect).all()
    instant = transport_modes(moving, h, 2.0, "instant")
    assert instant[1, 2] == CREEP and instant[2, 2] == SALTATION and instant[3, 3] == CREEP
    t = np.arange(5) * 0.5
    vx = np.where(moving, 1.0, 0.0)
    g = GrainStatistics(bed_surface="run").compute(snaps(t, h + 4.0, vx, 0 * vx), WIDTH, 4.0)
    ms = g.mode_series
    assert ms["rest"].tolist() == [1.0, 0.5, 0.5, 0.5, 0.75]
    assert ms["creep"].tolist() == [0.0, 0.25, 0.25, 0.0, 0.0]
    assert ms["saltation"].tolist() == [0.0, 0.25, 0.25, 0.5, 0.25]
    assert (ms["rest"] + ms["creep"] + ms["saltation"]).tolist() == [1.0] * 5
    assert g.mode_shares["saltation"] == pytest.approx(1.25 / 5)
    assert g.mode_shares["creep"] == pytest.approx(0.5 / 5)
    # of the 7 moving grain-snapshots, 5 are in saltation
    assert g.mode_shares["saltation_of_moving"] == pytest.approx(5 / 7)
    # B's rest between hops is not bounded (it never hops again): no waiting times
    assert len(waiting_times(t, moving)) == 0


def test_snapshot_bed_surface_comes_from_the_callers_estimator():
    # analysis imports nothing from pycoupling: y_s per snapshot is the caller's function
    s = snaps([0.0, 1.0], [[5.0, 6.0], [5.0, 9.0]], [[0.0, 0.0], [0.0, 1.0]], [[0.0, 0.0]] * 2)
    with pytest.raises(ValueError, match="surface_height"):
        GrainStatistics().compute(s, WIDTH)
    seen = []

    def estimator(y, d, width):
        seen.append((float(np.max(y)), width))
        return 4.0 + len(seen)
    g = GrainStatistics().compute(s, WIDTH, surface_height=estimator)
    assert seen == [(6.0, WIDTH), (9.0, WIDTH)]
    assert list(g.mode_series["y_s"]) == [5.0, 6.0]


def test_grains_must_keep_their_identity():
    a = snaps([0.0], [[5.0, 5.0]], [[0.0, 0.0]], [[0.0, 0.0]])
    b = snaps([1.0], [[5.0, 5.0]], [[0.0, 0.0]], [[0.0, 0.0]], d=[1.0, 1.2])
    with pytest.raises(ValueError, match="not those"):
        GrainStatistics().compute(a + b, WIDTH)


# -- tiny real runs ----------------------------------------------------------------
def _engine_ok(engine: str) -> bool:
    return engine == "edmd" or shutil.which("liggghts") is not None


@pytest.mark.parametrize("engine", ["edmd", "liggghts"])
def test_statistics_from_a_real_run(engine, tmp_path):
    if not _engine_ok(engine):
        pytest.skip("the liggghts binary is not on the PATH")
    from pycoupling.report.grain_report import grain_statistics
    from pycoupling.runner import run_scene
    from pycoupling.scene import load_scene

    scene = load_scene("saltation-log", {"box.width": 10.0, "bed.n_grains": 40,
                                         "run.duration": 2.0, "run.snapshot_interval": 0.5,
                                         "fluid.u_star": 0.4, "grains.mass_model": "sphere",
                                         "grains.size_distribution": "bidisperse"})
    run_scene(scene, engine, tmp_path)
    g = grain_statistics(tmp_path, t_min=0.5)
    assert np.allclose(g.times, [0.0, 0.5, 1.0, 1.5, 2.0])
    ms = g.mode_series
    assert (ms["n_mobile"] == 40).all()
    assert np.allclose(ms["rest"] + ms["creep"] + ms["saltation"], 1.0)
    assert ms["rest"].iloc[0] == 1.0  # the deposited bed starts at rest
    assert ms["n_moving"].iloc[1:].sum() > 0, "u* = 0.4 moves some grains within 2 t0"
    for c in ("vx", "vy"):
        pdf = g.velocity_pdf[c]
        assert np.sum(pdf["density"] * (pdf["hi"] - pdf["lo"])) == pytest.approx(1.0)
    seg = g.segregation.set_index("size_class")
    assert set(seg.index) == {"small", "large", "all"}
    assert seg.loc["small", "n_grains"] + seg.loc["large", "n_grains"] == 40
    assert math.isfinite(g.segregation_index)
    # the run's own y_s (from the initial bed) is accepted too
    g_run = grain_statistics(tmp_path, GrainStatistics(bed_surface="run"))
    assert g_run.mode_series["y_s"].nunique() == 1
    row = g.summary_row()
    assert row["n_snapshots"] == 4 and row["snapshot_interval"] == pytest.approx(0.5)


def test_report_section_from_a_tiny_grains_study(tmp_path):
    """A [study.grains] table plans one run per engine with snapshots; the
    report section computes from their folders and writes its table and figures."""
    if not _engine_ok("liggghts"):
        pytest.skip("the liggghts binary is not on the PATH")
    from pycoupling.report.grain_report import grain_section
    from pycoupling.report.runs import collect
    from pycoupling.results import write_params
    from pycoupling.sweep import execute_run, plan, plan_rows
    from pycoupling.sweepfile import load_sweep
    from pycoupling.sweepplan import write_plan

    sweep = tmp_path / "tiny.toml"
    sweep.write_text('engines = ["edmd", "liggghts"]\n'
                     '[set]\n"box.width" = 10.0\n"bed.n_grains" = 40\n"run.duration" = 2.0\n'
                     '"grains.mass_model" = "sphere"\n'
                     '[profile.log]\nscene = "saltation-log"\nu_star = [0.3]\n'
                     '[study.grains]\nset = { "run.snapshot_interval" = 0.5 }\n'
                     'runs = [{ profile = "log", u_star = 0.4, '
                     'set = { "grains.size_distribution" = "bidisperse" } }]\n')
    spec = load_sweep(sweep)
    runs = [r for r in plan(spec) if r.study == "grains"]
    assert [r.engine for r in runs] == ["edmd", "liggghts"]
    assert len({r.pair_key for r in runs}) == 1 and runs[0].folder_name.startswith("grains-")
    for r in runs:
        folder = tmp_path / "runs" / r.folder_name
        folder.mkdir(parents=True)
        write_params(folder, r.params())
        assert execute_run(r.scene, r.engine, str(folder))["status"] == "ok"
    write_plan(tmp_path, "tiny", "", *plan_rows(spec, runs))
    fig_dir = tmp_path / "figures"
    fig_dir.mkdir()
    lines = grain_section(tmp_path, collect(tmp_path), fig_dir)
    text = "\n".join(lines)
    assert lines[0] == "## Grain statistics" and "statistics failed" not in text
    table = __import__("pandas").read_csv(tmp_path / "grainstats.csv")
    assert sorted(table["engine"]) == ["edmd", "liggghts"]
    assert np.allclose(table["share_rest"] + table["share_creep"] + table["share_saltation"], 1)
    for name in ("grains_modes.png", "grains_waits.png", "grains_segregation.png"):
        assert (fig_dir / name).exists()
