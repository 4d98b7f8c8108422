"""The flux-law chart (analysis/charts.py) and the dimensionless numbers on its
secondary axes (analysis/dimensionless.py)."""
import math

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from analysis.charts import flux_law_chart, flux_law_figure, reason_category
from analysis.dimensionless import (FLUIDS, GRAIN_DIAMETER, SAND_DENSITY, dimensionless_flux,
                                    dimensionless_table, shields_number, u_star_from_shields)
from analysis.fits import fit_points, flux_model
from analysis.replicas import pool_bed_scatter, replica_points

AIR, WATER = FLUIDS


def test_shields_number_and_dimensionless_flux_from_dimensional_values():
    """Against the definitions of MODEL.md computed in SI units: a grain of
    0.25 mm quartz, u* = 0.5 sqrt(g d), and a flux of Q = 2 (sphere masses per t0)
    in a slab one diameter deep."""
    g, d, rho_p = 9.81, GRAIN_DIAMETER, SAND_DENSITY
    for fluid in (AIR, WATER):
        u_si = 0.5 * math.sqrt(g * d)
        theta = fluid.density * u_si ** 2 / ((rho_p - fluid.density) * g * d)
        assert shields_number(0.5, fluid) == pytest.approx(theta, rel=1e-12)
        assert u_star_from_shields(theta, fluid) == pytest.approx(0.5, rel=1e-12)
        mass = rho_p * math.pi * d ** 3 / 6
        # MODEL.md's Q is (1/L) sum m_i v_x,i: mass per time through a vertical line of
        # the 2-D slab, Q m / t0 in kg/s; per metre of span (the slab is d deep):
        q = 2.0 * mass / math.sqrt(d / g) / d
        s = rho_p / fluid.density
        q_star = q / (rho_p * d * math.sqrt((s - 1) * g * d))
        assert dimensionless_flux(2.0, fluid) == pytest.approx(q_star, rel=1e-12)
        table = dimensionless_table(pd.DataFrame({"u_star": [0.5], "Q_s": [2.0],
                                                  "Q_s_err": [0.2]}))
        assert table[f"q_{fluid.name}_kg_m_s"].iloc[0] == pytest.approx(q, rel=1e-12)
        assert table[f"Qstar_{fluid.name}_err"].iloc[0] == pytest.approx(0.1 * q_star)
    assert AIR.s == pytest.approx(2208.33, rel=1e-5) and WATER.s == 2.65
    with pytest.raises(ValueError, match="mass_model = 'cube'"):
        dimensionless_flux(1.0, AIR, "cube")


def law_points():
    rng = np.random.default_rng(1)
    rows = []
    for u in [0.15, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6]:
        for _ in range(3):
            q = flux_model("power", u, 7.5, 0.2, 2.0)
            rows.append({"engine": "edmd", "profile": "log", "u_star": u,
                         "Q_s": q * (1 + 0.1 * rng.normal()), "Q_s_err": 0.03 * q + 1e-3,
                         "exclude": {0.35: "not saturated",
                                     0.6: "bed exhausted: only 1.5 grain layers at rest"}
                         .get(u, "")})
    return pool_bed_scatter(replica_points(pd.DataFrame(rows)))


def test_chart_marks_excluded_points_counts_replicas_and_keeps_log_axis_measured(tmp_path):
    points = law_points()
    fits = {"edmd": fit_points(points)}
    fig = flux_law_figure(points, fits, "log", forms=("power", "alpha2"))
    linear, loglog = fig.axes[:2]
    labels = linear.get_legend_handles_labels()[1]
    assert "edmd, left out: not saturated" in labels
    assert "edmd, left out: bed exhausted" in labels
    assert any(label.startswith("edmd: u_t = ") and "alpha = " in label for label in labels)
    assert "edmd: alpha2 fit" in labels
    # replica counts beside each point
    texts = [t.get_text() for t in linear.texts]
    assert texts.count("3") == len(points)
    # the log axis spans the measured fluxes (with their error bars), not the
    # fitted curve's tail towards the threshold (it reached 1e-11 before)
    q = points["Q_s"]
    lo, hi = loglog.get_ylim()
    assert lo >= (q - points["Q_s_err"]).clip(lower=q.min()).min() / 1.6
    assert hi <= (q + points["Q_s_err"]).max() * 1.6
    # secondary axes: Shields numbers and Q* for water (linear panel) and air (log)
    sec = linear.child_axes + loglog.child_axes
    names = [a.get_xlabel() + a.get_ylabel() for a in sec]
    assert any("Shields number, quartz sand in water" in n for n in names)
    assert any("Shields number, quartz sand in air" in n for n in names)
    assert any("Q*, quartz sand in air" in n for n in names)
    assert any("Bagnold 1941" in t.get_text() for t in fig.texts)
    plt.close(fig)
    path = flux_law_chart(points, fits, tmp_path / "flux.png", "log")
    assert path.stat().st_size > 10_000 and not list(tmp_path.glob(".*tmp*"))


def test_chart_takes_the_report_s_per_run_table_and_single_fits(tmp_path):
    """The report's call today: one row per run with `saturated`, {engine: fit}."""
    runs = pd.DataFrame({"engine": ["edmd"] * 5, "u_star": [0.2, 0.3, 0.4, 0.5, 0.6],
                         "Q_s": [0.0, 0.08, 0.3, 0.68, 1.2],
                         "Q_s_err": [0.0, 0.01, 0.02, 0.03, 0.05],
                         "saturated": [True, True, True, False, True]})
    fit = fit_points(runs.assign(excluded=np.where(runs["saturated"], "", "x")),
                     forms=("power",))["power"]
    fig = flux_law_figure(runs, {"edmd": fit, "liggghts": None}, "parabolic")
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "edmd, left out: not saturated" in labels
    assert "Q_s = 0 (on the lower edge)" in fig.axes[1].get_legend_handles_labels()[1]
    assert fig.axes[1].get_ylim()[0] > 1e-3
    plt.close(fig)


def test_reason_category():
    assert reason_category("not saturated (2 of 3); 1 usable, 2 needed") == "not saturated"
    assert reason_category("bed exhausted: only 1.2 grain layers") == "bed exhausted"
    assert reason_category("") == "excluded"


def test_flux_law_chart_with_an_infinite_error_bar(tmp_path):
    """A point whose error bar is unknown (one replica: infinite) is drawn and
    does not stretch the log panel's limits to infinity."""
    points = pd.DataFrame({"engine": ["edmd"] * 3, "u_star": [0.4, 0.5, 0.6],
                           "Q_s": [0.1, 0.3, 0.6], "Q_s_err": [0.01, np.inf, 0.05],
                           "excluded": ["", "", ""]})
    fig = flux_law_figure(points, {}, "test")
    lo, hi = fig.axes[1].get_ylim()
    assert np.isfinite(lo) and np.isfinite(hi) and hi < 10


@pytest.mark.parametrize("profile, u", [("log", 0.8), ("parabolic", 3.0)])
def test_the_secondary_axes_of_runs_with_their_own_fluid(profile, u):
    """Runs with fluid feedback have a fluid (s, rho_p, the drag time): their
    figures' Theta and Q* are analysis.feedback_laws' (for the film Theta ~ u*, not
    the u*^2 of a unit conversion), on both panels; each function and its inverse
    agree to round-off.  Without one, quartz sand in water and in air."""
    from analysis import feedback_laws
    from analysis.charts import secondary_scales
    own = {"fluid_profile": profile, "density_ratio": 2.65, "rho_p": 6 / np.pi, "tau_drag": 1.0}
    scales = secondary_scales("sphere", own)
    assert len(scales) == 2
    for x_label, fx, fx_inv, y_label, fq, fq_inv in scales:
        assert "own fluid (s = 2.65)" in x_label and "own fluid (s = 2.65)" in y_label
        theta = float(feedback_laws.shields_number(profile, u, 2.65, 1.0))
        assert float(fx(np.array([u]))[0]) == pytest.approx(theta, rel=1e-12)
        assert float(fx_inv(np.array([theta]))[0]) == pytest.approx(u, rel=1e-12)
        qstar = float(feedback_laws.dimensionless_flux(2.0, 6 / np.pi, 2.65))
        assert float(fq(2.0)) == pytest.approx(qstar, rel=1e-12)
        assert float(fq_inv(qstar)) == pytest.approx(2.0, rel=1e-12)
    water, air = secondary_scales("sphere")
    assert "in water" in water[0] and "in air" in air[0]
