"""make bench, section 6 (pycoupling.bench): where the event-driven engine's
work goes over a bed, tallied by depth below the bed surface.  Its figures
are measurements, not assertions; these tests check the tally itself."""
import numpy as np
import pytest

from pycoupling.bed import build_bed
from pycoupling.bench import DEPTH_BANDS, cost_by_depth, faster_by_depth
from pycoupling.edmd.engine import Simulation
from pycoupling.scene import load_scene
from pycoupling.snapshots import Snapshot

SMALL = {"box.width": 20.0, "bed.n_grains": 80, "grains.mass_model": "sphere"}


def scene(u_star):
    return load_scene("saltation-log").replace(**{**SMALL, "fluid.u_star": u_star})


def test_a_bed_without_flow_is_asleep_and_costs_nothing_at_every_depth():
    """u* = 0: the deposited grains are held and fall asleep (the held ones at
    t = 0, the rest as they settle), so after 5 t0 nothing is awake, nothing is
    faster than sleep_velocity and no grain's motion changes; every mobile grain
    is in one band at every sample."""
    s = scene(0.0)
    t = cost_by_depth(s, warm=5.0, duration=1.0)
    n_mobile = int(np.count_nonzero(~build_bed(s).fixed))
    assert t["grains"].sum() == pytest.approx(n_mobile, abs=1e-12)
    seen = t["grains"] > 0
    assert (t.loc[seen, "awake_share"] == 0).all()
    assert (t.loc[seen, "faster_share"] == 0).all()
    assert (t.loc[seen, "changes_per_grain_per_t0"] == 0).all()


def test_the_bands_changes_add_up_to_every_grain_s_changes_over_the_window():
    """With transport (u* = 0.6): the changes tallied over the bands equal the
    whole bed's, counted on a second, identical run (the engine is
    deterministic); the shares sum to 1, and grains in flight (more than 2 d
    above the surface) are awake."""
    s = scene(0.6)
    warm, duration, sample = 2.0, 2.0, 0.25
    t = cost_by_depth(s, warm, duration, sample)
    sim = Simulation(s, build_bed(s))
    sim.advance(warm)
    before = sim.arr.count[sim.mobile].sum()
    for k in range(1, int(duration / sample) + 1):  # the same stops as the tally's
        sim.advance(warm + k * sample)
    total = sim.arr.count[sim.mobile].sum() - before
    assert total > 0
    steps = duration / sample
    tallied = np.nansum(t["changes_per_grain_per_t0"] * t["grains"] * steps * sample)
    assert tallied == pytest.approx(total, rel=1e-12)
    assert t["share"].sum() == pytest.approx(1.0, rel=1e-12)
    flying = t[(t["band_lo"] >= 2.0) & (t["grains"] > 0)]
    assert (flying["awake_share"] == 1.0).all()


def test_the_faster_share_counts_mobile_grains_by_band():
    """Synthetic snapshots: grains at known heights and speeds (fixed ones
    left out, however fast), surface at y = 10, threshold 0.02."""
    y = np.array([0.0, 5.0, 5.5, 9.0, 9.5, 13.0, 5.2])
    speed = np.array([0.5, 0.03, 0.01, 0.019, 0.021, 2.0, 0.3])
    fixed = np.array([True, False, False, False, False, False, False])
    n = len(y)
    snap = Snapshot(0.0, np.zeros(n), y, speed * 0.6, speed * 0.8, np.zeros(n), np.ones(n), fixed)
    share = faster_by_depth([snap, snap], 10.0, 0.02)
    band = {lo: share[k] for k, lo in enumerate(DEPTH_BANDS[:-1])}
    assert band[-6.0] == pytest.approx(2 / 3)  # y = 5, 5.5, 5.2: two faster
    assert band[-2.0] == pytest.approx(1 / 2)  # y = 9, 9.5: only 0.021
    assert band[2.0] == 1.0                    # y = 13
    assert np.isnan(band[-12.0])               # the fixed grain's band (h = -10): empty
