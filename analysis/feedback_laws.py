"""The flux law of runs with fluid feedback in dimensionless form, and the
published laws it is set beside (the report's 'Fluid feedback' section,
pycoupling/report/feedback_report.py).  Numbers only; the charts are in
analysis/feedback_charts.py.

Units of MODEL.md: lengths in d, times in t0 = sqrt(d/g), masses in the mean
grain's mass m, that of the grain of the mean diameter (m_i = d_i^3 for sphere
masses, d_i^2 for disk masses; g = d = m = 1).  A run with feedback has its own fluid: the
density ratio s = rho_p / rho_f of its scene (fluid.density_ratio), rho_p =
m / V of its grains (V = pi d^3/6 for sphere masses, pi d^2/4 x 1 d for disk
masses: pycoupling.fluid_column.particle_density) and the Stokes viscosity of
its drag time.  The Shields number and Q* below are those of that fluid, not
of quartz sand in air or water (analysis/dimensionless.py, the flux-law
charts' secondary axes).

- Shields number Theta = tau / ((rho_p - rho_f) g d), tau the total stress at
  the bed that the flow sets (not the fluid's share of it): rho_f u*^2 for the
  log profile, 2 mu u*/d with mu = rho_p d^2/(18 tau_drag) for the laminar
  film (``shields_number``; the runs' summaries give the same number as
  fluid_feedback.shields_number, from pycoupling.fluid_column.relations).
- Q* = q / (rho_p d sqrt((s - 1) g d)), q the mass flux per unit width
  (``dimensionless_flux``).

The published laws (``mpm``, ``wong_parker``, ``laminar_cubic_guide``):
- Meyer-Peter & Mueller 1948: Q* = 8 (Theta - 0.047)^1.5;
- Wong & Parker 2006 (J. Hydraul. Eng. 132, 1159), the same data re-analysed:
  Q* = 3.97 (Theta - 0.0495)^1.5;
  both turbulent bedload in water, zero below their thresholds
  (the coefficients as /work/shared/FEEDBACK.md gives them);
- laminar bedload: Q* grows about as Theta^3 well above threshold
  (Kidanemariam & Uhlmann 2014, IJMF 67, 174, DNS, whose abstract says the
  particle flow rate "varies with the third power of the Shields number once
  the known threshold value is exceeded"; Charru, Mouilleron & Eiff 2004, JFM
  519, 55, the erosion-deposition model; Aussillous et al. 2013, JFM 736, 594,
  the experiments).  The project's sources give the exponent only, no
  prefactor: ``laminar_cubic_guide`` is C Theta^3 for a C the caller states,
  a slope to compare with, not a value.
None of them is fitted to the runs.
"""
from __future__ import annotations

import math

import numpy as np

#: Meyer-Peter & Mueller 1948 and Wong & Parker 2006: Q* = a (Theta - Theta_c)^1.5
MPM = (8.0, 0.047, 1.5)
WONG_PARKER = (3.97, 0.0495, 1.5)
#: the laminar law's exponent (Kidanemariam & Uhlmann 2014; module notes)
LAMINAR_EXPONENT = 3.0


def dimensionless_flux(flux, rho_p, density_ratio):
    """Q* = q / (rho_p d sqrt((s - 1) g d)) of the project's flux Q.

    The project's flux (MODEL.md, 'Measured quantities') is
    Q = (1/L) sum_i (m_i/m) v_x,i in 2D, in units of m / t0: the mass that
    crosses a vertical line per t0, of a quasi-2D slab one d thick (the slab
    of the fluid's stress balance too: pycoupling.fluid_column.bed_area).  Per
    unit width of that slab it is q = Q m / (t0 d), mass per time per length.
    In 3D the engines divide by the span D as well, Q = (1/(L D)) sum m_i v_x,i,
    which is already m / (t0 d).  So in both, in units of m, d and t0,
    q = Q numerically, and with g = d = 1

        Q* = Q / (rho_p sqrt(s - 1)),

    rho_p in m / d^3: 6/pi for sphere masses (Q* = (pi/6) Q / sqrt(s - 1), the
    k Q / sqrt(s - 1) of analysis/dimensionless.py with k = pi/6), 4/pi for
    disk masses (a disk of diameter d in a slab one d thick).  In SI units,
    q [kg/(m s)] = Q m / (t0 d) with m = rho_p V, t0 = sqrt(d/g), and the same
    Q* follows (tests/test_feedback_report.py does it both ways).

    flux: Q (scalar or array); rho_p: the grains' density in m / d^3 (a run's
    fluid_feedback.rho_p); density_ratio: s = rho_p / rho_f, > 1.
    """
    s = float(density_ratio)
    if not s > 1.0:
        raise ValueError(f"density_ratio = {density_ratio!r}: s = rho_p / rho_f > 1")
    if not float(rho_p) > 0.0:
        raise ValueError(f"rho_p = {rho_p!r}: a density > 0 (m / d^3)")
    return np.asarray(flux, float) / (float(rho_p) * math.sqrt(s - 1.0))


def shields_number(fluid_profile: str, u_star, density_ratio, tau_drag=1.0):
    """Theta = tau_bed / ((rho_p - rho_f) g d) with g = d = 1 (module notes):

    - log: tau_bed = rho_f u*^2, so Theta = u*^2 / (s - 1);
    - parabolic: tau_bed = 2 mu u*/d, mu = rho_p d^2/(18 tau_drag), so
      Theta = s u* / (9 (s - 1) tau_drag).

    rho_p drops out of both.  u* in sqrt(g d), tau_drag in t0."""
    s = float(density_ratio)
    if not s > 1.0:
        raise ValueError(f"density_ratio = {density_ratio!r}: s = rho_p / rho_f > 1")
    u = np.asarray(u_star, float)
    if fluid_profile == "log":
        return u * u / (s - 1.0)
    if fluid_profile == "parabolic":
        return s * u / (9.0 * (s - 1.0) * float(tau_drag))
    raise ValueError(f"fluid_profile = {fluid_profile!r}: 'log' or 'parabolic'")


def u_star_from_shields(fluid_profile: str, theta, density_ratio, tau_drag=1.0):
    """The inverse of ``shields_number`` (u* >= 0; Theta below 0 is taken as 0)."""
    th = np.clip(np.asarray(theta, float), 0.0, None)
    unit = float(shields_number(fluid_profile, 1.0, density_ratio, tau_drag))  # at u* = 1
    return np.sqrt(th / unit) if fluid_profile == "log" else th / unit


def _excess_law(theta, coefficient, threshold, exponent):
    excess = np.clip(np.asarray(theta, float) - threshold, 0.0, None)
    return coefficient * excess ** exponent


def mpm(theta):
    """Meyer-Peter & Mueller 1948: Q* = 8 (Theta - 0.047)^1.5, 0 below."""
    return _excess_law(theta, *MPM)


def wong_parker(theta):
    """Wong & Parker 2006: Q* = 3.97 (Theta - 0.0495)^1.5, 0 below."""
    return _excess_law(theta, *WONG_PARKER)


def laminar_cubic_guide(theta, coefficient):
    """C Theta^3: the laminar law's slope (module notes) through a stated C."""
    return float(coefficient) * np.asarray(theta, float) ** LAMINAR_EXPONENT


def owen_ratio(fluid_profile: str, u_star, u_threshold):
    """tau_t / tau at u*: what tau_f(bed) / tau would be if the fluid stress at
    the bed fell exactly to the threshold's stress (Owen 1964), with the
    threshold u_t of a fitted flux law: (u_t / u*)^2 for the log profile
    (tau ~ u*^2), u_t / u* for the laminar film (tau ~ u*); 1 where u* <= u_t."""
    u = np.asarray(u_star, float)
    ratio = np.asarray(u_threshold, float) / u
    ratio = ratio ** 2 if fluid_profile == "log" else ratio
    return np.where(u > u_threshold, ratio, 1.0)


def relative_half_width(value: float, lo: float, hi: float) -> float:
    """The larger distance from a value to its interval's ends, over the value:
    the issue's test 'the exponent's 95 % interval is at most +-25 % of its
    value' is relative_half_width(alpha, lo, hi) <= 0.25."""
    if not (math.isfinite(value) and math.isfinite(lo) and math.isfinite(hi)) or value == 0:
        return math.nan
    return max(value - lo, hi - value) / abs(value)
