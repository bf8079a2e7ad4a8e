"""The pre-set period [t_ps, t_f] (Sec. 3.2, eq. 39-42; A.5).

Joints ramp from rest at t_ps to u_m^f at t_f with constant acceleration (eq. 40), so
``theta(t) = theta_f - u_f (t_f - t) + u_f (t_f - t)^2 / (2 dt_ps)`` (eq. 41). ``dt_ps`` is
``max_preset`` (10 s, Table 1) shortened until every non-continuous joint stays within its limits
(the motion is monotone, so the end points decide). The base is rotation-floating (``n0 = 0``,
eq. 42): its attitude and rate follow from the full multibody dynamics integrated *backwards*
from the capture state under Step 1's force, which acts at the base CoM - off the chaser CoM - and
so changes the chaser's angular momentum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.chaser import ChaserModel, ChaserState
from ..model.dynamics import chaser_state, integrate_prescribed, state_vector
from .terminal import TerminalState

Array = NDArray[np.float64]


def preset_duration(model: ChaserModel, theta_f: Array, u_f: Array, max_preset: float) -> float:
    """Largest dt_ps <= max_preset keeping theta(t_ps) = theta_f - u_f dt_ps / 2 within limits.

    Returns 0.0 when theta_f itself violates a limit.
    """
    dt = float(max_preset)
    for i in range(model.n):
        if model.continuous[i]:
            continue
        lo, hi = model.joint_min[i], model.joint_max[i]
        if not (lo - 1e-12 <= theta_f[i] <= hi + 1e-12):
            return 0.0
        if u_f[i] > 0:
            dt = min(dt, 2.0 * (theta_f[i] - lo) / u_f[i])
        elif u_f[i] < 0:
            dt = min(dt, 2.0 * (theta_f[i] - hi) / u_f[i])
    return max(dt, 0.0)


@dataclass(frozen=True)
class PresetProfile:
    """Joint motion of the pre-set period: theta(t), u_m(t), du_m/dt, all [n] (eq. 39-41)."""

    t_ps: float
    t_f: float
    theta_f: Array
    u_f: Array

    @property
    def duration(self) -> float:
        return self.t_f - self.t_ps

    def accel(self, t: float) -> Array:
        return self.u_f / self.duration

    def theta(self, t: float | Array) -> Array:
        tau = np.asarray(t, float)[..., None] - self.t_ps
        return self.theta_f - 0.5 * self.u_f * self.duration + 0.5 * self.u_f * tau**2 / self.duration

    def rate(self, t: float | Array) -> Array:
        tau = np.asarray(t, float)[..., None] - self.t_ps
        return self.u_f * tau / self.duration


@dataclass(frozen=True)
class PresetMotion:
    """Sampled pre-set period: times t [k] (increasing, t_ps .. t_f) and the chaser state there.

    x [k x (13 + 2n)] integration states (see :mod:`capdet_mc.verification.simulate`), tau_m [k x n] joint
    torques that realise the ramp, states: ChaserState per sample (paper convention).
    """

    profile: PresetProfile
    t: Array
    x: Array
    tau_m: Array

    def state(self, i: int, n: int) -> ChaserState:
        return chaser_state(self.x[i], n)


def integrate_preset(
    model: ChaserModel, terminal: TerminalState, profile: PresetProfile, force: object, knots: Array, samples: Array
) -> PresetMotion:
    """Integrate the rotation-floating base backwards from capture (eq. 42, 59) at sample times."""
    x_f = state_vector(ChaserState(terminal.r0, terminal.q0, terminal.theta, terminal.u))
    t, x, tau = integrate_prescribed(model, x_f, profile.t_f, profile.t_ps, force, knots, profile.accel, samples)  # type: ignore[arg-type]
    return PresetMotion(profile, t, x, tau)
