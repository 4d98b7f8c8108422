"""Scene units <-> SI, and the contact calibration of the soft-sphere model.

Scenes are in units of d (mean grain diameter), g and t0 = sqrt(d/g)
(MODEL.md); a LIGGGHTS deck is in SI for a grain diameter d = diameter_m and a
density rho that the scene's [liggghts] table sets.  The unit mass m is the
mass of a sphere of the mean diameter, rho pi d^3 / 6, so that m_i / m =
(d_i / d)^3, as for the event-driven engine's mass_model = 'sphere'.

Contact calibration.  LIGGGHTS 3.8 derives its contact coefficients from
material constants; we choose them so that a head-on contact of two mean
grains lasts t_contact and has normal restitution r:

- Hertz (pair_style gran model hertz, normal_model_hertz.h): with
  Y* = Y / (2 (1 - nu^2)), R* = d/4, m* = m/2, delta the overlap,
    m* delta'' = -(4/3) Y* sqrt(R* delta) delta
                 - 2 sqrt(5/6) b sqrt(2 Y* sqrt(R* delta) m*) delta'
  with b = -ln(e_in) / sqrt(ln(e_in)^2 + pi^2) for LIGGGHTS' input
  restitution e_in.  In the units delta = v T x, t = T s with
  T = (3 m* / (4 Y* sqrt(R*) sqrt(v)))^(2/5) this is
    x'' = -x^(3/2) - sqrt(5) b x^(1/4) x',   x(0) = 0, x'(0) = 1,
  the same for every impact speed v: the restitution is speed-independent.
  We solve this equation for its restitution e(b) and duration s(b), choose
  b so that e(b) = r, pass the e_in of that b to LIGGGHTS, and set Y so that
  s(b) T = t_contact at the reference speed v = contact_velocity.  The
  duration varies as v^(-1/5) around it.  (Numerically e(b) equals e_in to
  1e-9: LIGGGHTS' factor sqrt(5/6) makes the input exact; the solve is kept
  because it gives the duration s(b) and checks that.)
- Hooke (model hooke, normal_model_hooke.h): k_n = 16/15 sqrt(R*) Y*
  (15 m* V^2 / (16 sqrt(R*) Y*))^(1/5) with V the characteristic velocity
  (we pass contact_velocity), and a dashpot giving exactly e_in = r, so the
  duration pi / sqrt(k_n/m* - (gamma_n / 2 m*)^2) = t_contact gives
  k_n = m* (pi^2 + ln(r)^2) / t_contact^2, whatever the speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache


from ..scene import Scene, SceneError

G_SI = 9.81  # m/s^2: the unit g of the scene in the deck

#: the smallest restitution the Hertz calibration is asked to reach; below it
#: the damping term dominates and e(b) flattens out.
MIN_RESTITUTION = 0.05


@dataclass(frozen=True)
class Units:
    """SI values of the scene units: length d (m), time t0 (s), velocity
    sqrt(g d) (m/s), mass m (kg), energy m g d (J), force m g (N)."""
    length_m: float
    density: float
    gravity: float = G_SI

    @property
    def time_s(self) -> float:
        return math.sqrt(self.length_m / self.gravity)

    @property
    def velocity_m_s(self) -> float:
        return math.sqrt(self.gravity * self.length_m)

    @property
    def mass_kg(self) -> float:
        return self.density * math.pi / 6.0 * self.length_m ** 3

    @property
    def energy_j(self) -> float:
        return self.mass_kg * self.gravity * self.length_m

    @property
    def force_n(self) -> float:
        return self.mass_kg * self.gravity

    def as_dict(self) -> dict:
        return {"length_m": self.length_m, "time_s": self.time_s,
                "velocity_m_s": self.velocity_m_s, "mass_kg": self.mass_kg,
                "energy_j": self.energy_j, "force_n": self.force_n,
                "density_kg_m3": self.density, "gravity_m_s2": self.gravity}


def scene_units(scene: Scene) -> Units:
    return Units(scene.liggghts.diameter_m, scene.liggghts.density)


# -- Hertz with LIGGGHTS' damping, in reduced units ---------------------------
@lru_cache(maxsize=256)
def hertz_reduced_contact(b: float) -> tuple[float, float]:
    """(restitution, duration s) of x'' = -x^1.5 - sqrt(5) b x^0.25 x' from
    x = 0, x' = 1 until x returns to 0.  b = 0 gives (1, 3.2180)."""
    c = math.sqrt(5.0) * b

    def rhs(_s, u):
        x = max(u[0], 0.0)
        return [u[1], -x ** 1.5 - c * x ** 0.25 * u[1]]

    def back(_s, u):
        return u[0]
    back.terminal = True
    back.direction = -1
    from scipy.integrate import solve_ivp  # here: scipy is slow to import
    sol = solve_ivp(rhs, (0.0, 50.0), [0.0, 1.0], events=back, rtol=1e-10, atol=1e-12,
                    max_step=0.01, first_step=1e-6)
    if not sol.t_events[0].size:
        return 0.0, math.inf  # the grains stick: the overlap never returns to zero
    return float(-sol.y_events[0][0][1]), float(sol.t_events[0][0])


def beta_of_restitution(e: float) -> float:
    """LIGGGHTS' b = -ln e / sqrt(ln^2 e + pi^2) (b in [0, 1), e in (0, 1])."""
    le = math.log(e)
    return -le / math.sqrt(le * le + math.pi ** 2)


def restitution_of_beta(b: float) -> float:
    return math.exp(-math.pi * b / math.sqrt(1.0 - b * b))


@lru_cache(maxsize=256)
def hertz_input_restitution(r: float) -> tuple[float, float]:
    """(e_in, reduced duration s) for which LIGGGHTS' Hertz contact has
    restitution r.  r = 1 needs no damping."""
    if r >= 1.0:
        return 1.0, hertz_reduced_contact(0.0)[1]
    e, s = hertz_reduced_contact(beta_of_restitution(r))
    if abs(e - r) < 1e-7:  # LIGGGHTS' own mapping is exact: pass r itself
        return r, s
    from scipy.optimize import brentq
    b = brentq(lambda b: hertz_reduced_contact(b)[0] - r, 0.0, 0.95, xtol=1e-12)
    return restitution_of_beta(b), hertz_reduced_contact(b)[1]


@dataclass(frozen=True)
class Contact:
    """Material constants passed to LIGGGHTS and what they give.

    youngs_modulus in Pa; restitution_input is LIGGGHTS' coefficientRestitution
    (differs from the scene's r for Hertz, see the module docstring);
    stiffness is k_n of the mean pair in N/m for Hooke and the Hertz constant
    (4/3) Y* sqrt(R*) in N/m^1.5 for Hertz; t_contact_s is the duration of a
    head-on contact of two mean grains at contact_velocity.
    """
    model: str
    youngs_modulus: float
    poisson_ratio: float
    restitution: float
    restitution_input: float
    friction: float
    characteristic_velocity_m_s: float
    t_contact_s: float
    stiffness: float

    def duration_s(self, diameter: float, frozen_partner: bool, speed_m_s: float) -> float:
        """Head-on duration for two grains of `diameter` d (or one on a frozen
        one of the same size) at impact speed `speed_m_s`, scaled from the
        mean pair: Hertz t ~ m*^(2/5) R*^(-1/5) v^(-1/5), Hooke t ~ sqrt(m*/k)
        with k ~ R*^(2/5) m*^(1/5)."""
        mass_ratio = 2.0 if frozen_partner else 1.0  # m* = m/2, or m for a frozen partner
        m_scale = diameter ** 3 * mass_ratio
        r_scale = diameter  # a frozen partner of the same size has the same R*
        if self.model == "hertz":
            return (self.t_contact_s * m_scale ** 0.4 * r_scale ** -0.2
                    * (speed_m_s / self.characteristic_velocity_m_s) ** -0.2)
        return self.t_contact_s * (m_scale ** 0.8 / r_scale ** 0.4) ** 0.5


def calibrate_contact(scene: Scene, units: Units | None = None) -> Contact:
    """Young's modulus and LIGGGHTS restitution for the scene's t_contact and r."""
    units = units or scene_units(scene)
    lg, gr = scene.liggghts, scene.grains
    r = gr.restitution
    if r < MIN_RESTITUTION:
        raise SceneError(f"grains.restitution = {r!r} is not allowed with the liggghts engine: "
                         f"a number in [{MIN_RESTITUTION}, 1] (LIGGGHTS takes ln r, and the "
                         "damped Hertz contact cannot reach lower values)")
    nu = lg.poisson_ratio
    t_c = lg.t_contact * units.time_s
    v = lg.contact_velocity * units.velocity_m_s
    m_eff = 0.5 * units.mass_kg
    r_eff = 0.25 * units.length_m
    if lg.contact_model == "hertz":
        e_in, s = hertz_input_restitution(r)
        T = t_c / s
        y_eff = 3.0 * m_eff / (4.0 * math.sqrt(r_eff) * math.sqrt(v) * T ** 2.5)
        stiffness = 4.0 / 3.0 * y_eff * math.sqrt(r_eff)
    else:
        e_in = r
        le = math.log(r) if r < 1.0 else 0.0
        kn = m_eff * (math.pi ** 2 + le * le) / t_c ** 2
        y_eff = (kn / ((16.0 / 15.0) ** 0.8 * r_eff ** 0.4 * (m_eff * v * v) ** 0.2)) ** 1.25
        stiffness = kn
    return Contact(lg.contact_model, 2.0 * (1.0 - nu * nu) * y_eff, nu, r, e_in, gr.friction,
                   v, t_c, stiffness)
