"""The dynamics the plan neglects (assumption A.2, verified in Sec. 5.2): relative orbital motion and drag.

The plan's frame is inertial: origin at the target's CoM, axes fixed (Sec. 2.1, under A.2). With the target on a
circular orbit of radius ``a`` and mean motion ``n = sqrt(mu / a^3)``, a chaser at ``r`` from it feels, in those
*non-rotating* axes, the linearised tidal acceleration (the Clohessy-Wiltshire equations written in inertial
axes; no Coriolis or centrifugal term, the axes do not rotate)::

    g_CW(t, r) = n^2 (3 (o . r) o - r),     o(t) = cos(n t) o_0 + sin(n t) (h x o_0),

with ``o`` the radial (zenith) direction, ``h`` the orbit normal and t maneuver time. The orbit plane's
orientation in the plan's axes is configurable (``verify.orbit.normal``, default +z, and ``radial``, the
zenith at maneuver start, default +x: the paper chaser then starts on the R-bar, 10 m above the target).
With ``verify.orbit.drag``, the target is decelerated by its drag ``1/2 rho C_d A v^2`` (v = n a, the
atmosphere at rest in inertial space) along minus its orbital velocity ``h x o``; a drag-free chaser (the
paper's worst case) feels that as the relative acceleration ``+D / m_t (h x o)``. The field is affine in
position, ``g = G(t) r + b(t)``, and is evaluated at the chaser's CoM
(:func:`capdet_mc.model.dynamics.forward_rhs`). Neglected: its variation across the chaser (gravity-gradient
torques, 3 n^2 times an inertia difference: < 1e-4 N m at 500 km for this chaser, 1e-4 of the base torque
limit) and across the target, solar radiation pressure and the target's orbit decay.

The disturbance budget (:func:`disturbance_budget`) is the paper's order-of-magnitude estimate
``|r_CW''| ~ 3 n^2 r + 2 n r_dot`` (from CW in the rotating frame), as a share of the chaser's largest
acceleration F_max / m_c, evaluated on the plan's own r(t), r_dot(t) (max over the plan); its 2 n r_dot term is
the rotating frame's Coriolis term, which does not act in the plan's inertial axes, where the tidal term alone
is bounded by ``2 n^2 |r|`` (reported as ``tidal_500km``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..config import DragConfig, OrbitConfig

Array = NDArray[np.float64]

MU_EARTH = 3.986004418e14  #: m^3 / s^2 (WGS 84)
R_EARTH = 6378.137e3  #: m, equatorial radius (WGS 84)
GEO_ALTITUDE_KM = 35786.0  #: geostationary orbit, km above R_EARTH
LEO_ALTITUDE_KM = 500.0  #: the paper's low orbit (Sec. 5.2)


def mean_motion(altitude_km: float) -> float:
    """n = sqrt(mu / a^3) of a circular orbit at ``altitude_km`` above R_EARTH, rad/s."""
    a = R_EARTH + 1e3 * altitude_km
    return float(np.sqrt(MU_EARTH / a**3))


def drag_acceleration(altitude_km: float, drag: DragConfig, target_mass: float) -> float:
    """|D| / m_t (m/s^2): the target's drag deceleration 1/2 rho C_d A v^2 / m_t at the circular orbital speed
    v = sqrt(mu / a); ``drag.target_mass`` overrides ``target_mass`` (kg)."""
    a = R_EARTH + 1e3 * altitude_km
    v2 = MU_EARTH / a
    m_t = drag.target_mass if drag.target_mass is not None else target_mass
    return 0.5 * drag.density * drag.drag_coefficient * drag.area * v2 / m_t


@dataclass(frozen=True)
class OrbitField:
    """The relative acceleration field of the module docstring: n (rad/s), unit orbit normal h [3] and zenith o_0
    [3] at maneuver start (plan axes), drag deceleration of the target a_drag (m/s^2, 0 = none)."""

    n: float
    normal: Array
    radial0: Array
    a_drag: float = 0.0

    @classmethod
    def from_config(cls, cfg: OrbitConfig, target_mass: float) -> OrbitField:
        a_drag = drag_acceleration(cfg.altitude_km, cfg.drag, target_mass) if cfg.drag is not None else 0.0
        return cls(mean_motion(cfg.altitude_km), np.asarray(cfg.normal, float), np.asarray(cfg.radial, float), a_drag)

    def radial(self, t: float) -> Array:
        """o(t), the zenith at maneuver time t, plan axes [3]."""
        c, s = np.cos(self.n * t), np.sin(self.n * t)
        return c * self.radial0 + s * np.cross(self.normal, self.radial0)

    def field(self, t: float) -> tuple[Array, Array]:
        """(G [3 x 3], b [3]) with the relative acceleration g(r) = G r + b at maneuver time t (plan axes, m/s^2)."""
        o = self.radial(t)
        G = self.n**2 * (3.0 * np.outer(o, o) - np.eye(3))
        b = self.a_drag * np.cross(self.normal, o)  # the target's drag, felt by a drag-free chaser
        return G, b

    def acceleration(self, t: float, r: Array) -> Array:
        """g(t, r) for positions r [3] or [k x 3] relative to the target's CoM (plan axes), m/s^2."""
        G, b = self.field(t)
        return np.asarray(r) @ G.T + b


@dataclass(frozen=True)
class Budget:
    """Shares of the chaser's largest acceleration F_max / m_c (module docstring): cw_500km, cw_geo, cw_orbit (the
    paper's 3 n^2 r + 2 n r_dot, max over the plan; cw_orbit at the configured altitude, else None); tidal_500km
    (2 n^2 max |r|, the bound of the tidal term in inertial axes); drag (the paper's worst-case differential drag at
    500 km, DragConfig defaults); drag_orbit (the configured drag, else None); r_max (m), r_dot_max (m/s)."""

    cw_500km: float
    cw_geo: float
    cw_orbit: float | None
    tidal_500km: float
    drag: float
    drag_orbit: float | None
    r_max: float
    r_dot_max: float


def cw_estimate(r: Array, v: Array, n: float) -> float:
    """max over the plan of 3 n^2 |r| + 2 n |r_dot| (m/s^2), for relative positions r and velocities v [k x 3]."""
    return float(np.max(3.0 * n**2 * np.linalg.norm(r, axis=1) + 2.0 * n * np.linalg.norm(v, axis=1)))


def disturbance_budget(
    r: Array, v: Array, force_max: float, chaser_mass: float, target_mass: float, orbit: OrbitConfig | None = None
) -> Budget:
    """The budget of one plan from its CoM motion relative to the target's CoM, r [k x 3] (m) and v [k x 3] (m/s),
    the force bound (N), the chaser's and the target's masses (kg) and the configured orbit, if any."""
    a_max = force_max / chaser_mass
    n_leo, n_geo = mean_motion(LEO_ALTITUDE_KM), mean_motion(GEO_ALTITUDE_KM)
    r_max = float(np.max(np.linalg.norm(r, axis=1)))
    cw_orbit = drag_orbit = None
    if orbit is not None:
        cw_orbit = cw_estimate(r, v, mean_motion(orbit.altitude_km)) / a_max
        if orbit.drag is not None:
            drag_orbit = drag_acceleration(orbit.altitude_km, orbit.drag, target_mass) / a_max
    return Budget(
        cw_500km=cw_estimate(r, v, n_leo) / a_max,
        cw_geo=cw_estimate(r, v, n_geo) / a_max,
        cw_orbit=cw_orbit,
        tidal_500km=2.0 * n_leo**2 * r_max / a_max,
        drag=drag_acceleration(LEO_ALTITUDE_KM, DragConfig(), target_mass) / a_max,
        drag_orbit=drag_orbit,
        r_max=r_max,
        r_dot_max=float(np.max(np.linalg.norm(v, axis=1))),
    )
