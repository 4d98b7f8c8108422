"""From simulation units to the dimensionless numbers of sediment transport
(MODEL.md, 'Reference values from outside'), for sand in air and in water.

Simulation units: u* in sqrt(g d), Q in mean-grain masses per t0 per d of
width, t0 = sqrt(d / g).  With s = rho_p / rho_f:

- Shields number Theta = rho_f u*^2 / ((rho_p - rho_f) g d) = u*^2 / (s - 1),
  u* in sqrt(g d).
- Dimensionless flux Q* = q / (rho_p d sqrt((s - 1) g d)), q the mass flux
  per unit span (kg m^-1 s^-1).  The simulation is two-dimensional: its
  Q = (1/L) sum (m_i/m) v_x,i is the mass crossing a vertical line per time,
  Q m / t0 in kg/s.  It is read as a monolayer one grain diameter deep in
  the span, each grain a sphere (grains.mass_model = 'sphere', mass
  m = rho_p pi d^3 / 6) or a disk of thickness d ('disk', rho_p pi d^3 / 4).
  Then q = Q m / (t0 d) = k Q rho_p d sqrt(g d) with k = pi/6 or pi/4, and

      Q* = k Q / sqrt(s - 1).

Both are independent of the grain size; d only sets the dimensional values
(u* in m/s = u* sqrt(g d), q in kg/m/s), given for the grain size below.

These convert units only.  The model's drag (a response time tau, linear by
default) is not calibrated to either fluid, so its threshold need not sit at
the Shields number of real sand in air (about 0.01; Bagnold 1941) or in water
(about 0.03-0.05; Shields 1936): the axes say where the simulated u* would lie,
not that the model is sand in that fluid.

Values assumed (FLUIDS, GRAIN_DIAMETER):
- quartz sand, rho_p = 2650 kg/m^3 (the density of quartz; e.g. Kok et al.,
  Rep. Prog. Phys. 75, 106901, 2012; Soulsby, Dynamics of Marine Sands, 1997);
- air, rho_f = 1.2 kg/m^3 (dry air at 20 C and 1 atm: 1.204; the standard
  atmosphere at sea level, 15 C: 1.225);
- fresh water, rho_f = 1000 kg/m^3 (998 at 20 C; Soulsby 1997 uses 1027
  for sea water);
- grain diameter d = 0.25 mm, Bagnold's (1941) standard grain size D of his
  flux law (The Physics of Blown Sand and Desert Dunes), a medium sand;
- g = 9.81 m/s^2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

G = 9.81  # m/s^2
GRAIN_DIAMETER = 0.25e-3  # m (Bagnold 1941's standard grain)
SAND_DENSITY = 2650.0  # kg/m^3, quartz
MASS_FACTOR = {"sphere": math.pi / 6.0, "disk": math.pi / 4.0}


@dataclass(frozen=True)
class Fluid:
    name: str
    density: float  # kg/m^3

    @property
    def s(self) -> float:
        """Grain-to-fluid density ratio rho_p / rho_f (quartz sand)."""
        return SAND_DENSITY / self.density


FLUIDS = (Fluid("air", 1.2), Fluid("water", 1000.0))


def shields_number(u_star, fluid: Fluid):
    """Theta = u*^2 / (s - 1), u* in sqrt(g d) (module notes)."""
    return np.asarray(u_star, float) ** 2 / (fluid.s - 1.0)


def u_star_from_shields(theta, fluid: Fluid):
    """The inverse of shields_number (u* >= 0)."""
    return np.sqrt(np.clip(np.asarray(theta, float), 0.0, None) * (fluid.s - 1.0))


def flux_factor(fluid: Fluid, mass_model: str = "sphere") -> float:
    """k / sqrt(s - 1): Q* per unit of the simulation's Q (module notes)."""
    if mass_model not in MASS_FACTOR:
        raise ValueError(f"mass_model = {mass_model!r} is not allowed: 'sphere' or 'disk'")
    return MASS_FACTOR[mass_model] / math.sqrt(fluid.s - 1.0)


def dimensionless_flux(q, fluid: Fluid, mass_model: str = "sphere"):
    """Q* = q / (rho_p d sqrt((s - 1) g d)) of the simulation's Q."""
    return np.asarray(q, float) * flux_factor(fluid, mass_model)


def dimensionless_table(points: pd.DataFrame, value: str = "Q_s", error: str = "Q_s_err",
                        mass_model: str = "sphere", fluids=FLUIDS,
                        grain_diameter: float = GRAIN_DIAMETER) -> pd.DataFrame:
    """One row per point (columns u_star, ``value``, ``error`` and whatever else
    it has, kept) with, for each fluid: Theta_<fluid>, Qstar_<fluid>,
    Qstar_<fluid>_err, and the dimensional u_star_<fluid>_m_s and
    q_<fluid>_kg_m_s for the grain diameter given (m)."""
    out = points.copy()
    scale = math.sqrt(G * grain_diameter)
    for fluid in fluids:
        k = flux_factor(fluid, mass_model)
        out[f"Theta_{fluid.name}"] = shields_number(out["u_star"], fluid)
        out[f"Qstar_{fluid.name}"] = out[value] * k
        if error in out.columns:
            out[f"Qstar_{fluid.name}_err"] = out[error] * k
        out[f"u_star_{fluid.name}_m_s"] = out["u_star"] * scale
        # q = Q* rho_p d sqrt((s - 1) g d)
        out[f"q_{fluid.name}_kg_m_s"] = out[f"Qstar_{fluid.name}"] * SAND_DENSITY * \
            grain_diameter * math.sqrt((fluid.s - 1.0) * G * grain_diameter)
    return out


def assumptions_text(mass_model: str = "sphere", grain_diameter: float = GRAIN_DIAMETER) -> str:
    """The values assumed, in one line, for captions and reports."""
    fl = ", ".join(f"{f.name} {f.density:g} kg/m^3 (s = {f.s:.4g})" for f in FLUIDS)
    shape = "spheres" if mass_model == "sphere" else "disks of thickness d"
    return (f"quartz sand {SAND_DENSITY:g} kg/m^3 in {fl}; d = {grain_diameter * 1e3:g} mm "
            f"(Bagnold 1941); a monolayer of {shape} one diameter deep in the span; "
            "Theta = u*^2/(s - 1), Q* = q/(rho_p d sqrt((s - 1) g d)); unit conversion only, "
            "the model's drag is not calibrated to either fluid")
