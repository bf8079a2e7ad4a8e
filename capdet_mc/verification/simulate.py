"""Forward simulations of a plan on the full nonlinear multibody dynamics (eq. 1): open loop under the
planned controls, and closed loop with a sampled computed-torque tracking law.

Both integrate :func:`capdet_mc.model.dynamics.forward_rhs` (Pinocchio's ABA) with scipy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from ..model import conventions as cv
from ..model.chaser import ChaserModel, ChaserState
from ..model.comframe import reduced_terms
from ..model.dynamics import chaser_state, forward_rhs, state_vector, zoh
from .orbit import OrbitField

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Controls:
    """Open-loop controls as the guidance defines them.

    * f0: zero-order hold on Step 1's grid: ``f0[k]`` on ``[f_knots[k], f_knots[k+1])`` (eq. 45-47).
    * n0, tau_m at samples ``t_tau``: zero-order hold before ``t_hold_end`` (Step 2 holds its torques from row to
      row, and its rows are the true multibody flow under them) and linear interpolation after it (the pre-set
      period's torques are continuous inverse-dynamics samples).
    """

    f_knots: Array
    f0: Array
    t_tau: Array
    n0: Array
    tau_m: Array
    t_hold_end: float = -np.inf

    def force(self, t: float) -> Array:
        return zoh(self.f_knots, self.f0, t)

    def torques(self, t: float) -> tuple[Array, Array]:
        tt = self.t_tau
        k = min(max(int(np.searchsorted(tt, t, side="right")) - 1, 0), len(tt) - 1)
        if t < self.t_hold_end or k == len(tt) - 1:
            return self.n0[k], self.tau_m[k]
        w = (t - tt[k]) / (tt[k + 1] - tt[k])
        return (1 - w) * self.n0[k] + w * self.n0[k + 1], (1 - w) * self.tau_m[k] + w * self.tau_m[k + 1]


def simulate(model: ChaserModel, s0: ChaserState, controls: Controls, t_end: float, rtol: float = 1e-9,
             t_eval: Array | None = None, orbit: OrbitField | None = None, t_begin: float = 0.0) -> tuple[Array, Array]:
    """Open-loop forward simulation of eq. 1 from s0 at maneuver time t_begin to t_end; returns (t [k], x [k x dim]).

    Integrates piecewise between control knots so no zero-order-hold step is straddled. ``orbit``: the relative
    orbital dynamics (and drag) acting on the chaser's CoM (:mod:`capdet_mc.verification.orbit`); None = none.
    """
    data = model.new_data()
    x = state_vector(s0)

    def rhs(t: float, y: Array) -> Array:
        n0, tm = controls.torques(t)
        return forward_rhs(model, data, y, controls.force(t), n0, tm, None if orbit is None else orbit.field(t))

    hold = controls.t_tau[controls.t_tau <= controls.t_hold_end]
    inner = np.concatenate([controls.f_knots, hold])
    knots = np.unique(np.concatenate([[t_begin], inner[(inner > t_begin) & (inner < t_end)], [t_end]]))
    ts, xs = [t_begin], [x.copy()]
    for a, b in zip(knots[:-1], knots[1:], strict=True):
        ev = None if t_eval is None else t_eval[(t_eval > a) & (t_eval <= b)]
        dense = ev is not None and len(ev) > 0  # no t_eval: no dense-output evaluations, keep the end point
        sol = solve_ivp(rhs, (a, b), x, method="DOP853", rtol=rtol, atol=rtol * 1e-3, first_step=b - a, dense_output=dense)
        if not sol.success:
            raise RuntimeError(f"forward simulation failed at t={a:.3f}: {sol.message}")
        if dense:  # the requested samples, from the dense output; the segment still continues from its end b
            assert ev is not None
            ts.extend(ev.tolist())
            xs.extend(sol.sol(ev).T)
        else:
            ts.append(b)
            xs.append(sol.y[:, -1].copy())
        x = sol.y[:, -1].copy()
        x[3:7] /= np.linalg.norm(x[3:7])
    return np.asarray(ts), np.asarray(xs)


@dataclass(frozen=True)
class Reference:
    """A planned trajectory to track: rows t [k], q0 [k x 4], w0 [k x 3], theta [k x n], u_m [k x n].

    Between rows (the true flow under held controls, whose accelerations vary smoothly) the joint angles follow the
    cubic Hermite interpolant of the rows' angles and rates (exact for the pre-set period's constant acceleration),
    the base rate varies linearly, and the attitude is the rate's midpoint rotation from the row before, its
    mismatch with the next row's attitude (the rate is not exactly linear) taken out in proportion to time.
    """

    t: Array
    q0: Array
    w0: Array
    theta: Array
    u_m: Array

    def at(self, t: float) -> tuple[Array, Array, Array, Array, Array]:
        """(q0, w0, theta, u_m, a = [dw0; du_m]) at time t."""
        k = min(max(int(np.searchsorted(self.t, t, side="right")) - 1, 0), len(self.t) - 2)
        h = float(self.t[k + 1] - self.t[k])
        tau = min(max(float(t - self.t[k]), 0.0), h)
        s = tau / h
        dw = (self.w0[k + 1] - self.w0[k]) / h
        w = self.w0[k] + dw * tau
        # cubic Hermite: theta(s) = h00 th0 + h10 h u0 + h01 th1 + h11 h u1
        th0, th1, u0, u1 = self.theta[k], self.theta[k + 1], self.u_m[k], self.u_m[k + 1]
        th = (2 * s**3 - 3 * s**2 + 1) * th0 + (s**3 - 2 * s**2 + s) * h * u0 + (-2 * s**3 + 3 * s**2) * th1 + (s**3 - s**2) * h * u1
        um = ((6 * s**2 - 6 * s) * th0 + (-6 * s**2 + 6 * s) * th1) / h + (3 * s**2 - 4 * s + 1) * u0 + (3 * s**2 - 2 * s) * u1
        am = ((12 * s - 6) * (th0 - th1)) / h**2 + ((6 * s - 4) * u0 + (6 * s - 2) * u1) / h
        end = cv.quat_mul(cv.quat_exp(0.25 * (self.w0[k] + self.w0[k + 1]) * h), self.q0[k])
        miss = cv.quat_mul(self.q0[k + 1], cv.quat_conj(end))
        if miss[3] < 0:
            miss = -miss
        vec = miss[:3]
        half = float(np.arcsin(min(1.0, float(np.linalg.norm(vec)))))
        axis_half = vec * (half / max(float(np.linalg.norm(vec)), 1e-300))
        q = cv.quat_mul(cv.quat_exp(s * axis_half), cv.quat_mul(cv.quat_exp(0.25 * (self.w0[k] + w) * tau), self.q0[k]))
        return q, w, th, um, np.concatenate([dw, am])


def simulate_tracking(model: ChaserModel, s0: ChaserState, controls: Controls, ref: Reference, t_end: float,
                      n0_max: float, tau_max: Array, natural_frequency: float = 1.0, rate_hz: float = 10.0,
                      rtol: float = 1e-8, orbit: OrbitField | None = None,
                      t_begin: float = 0.0) -> tuple[Array, Array, float, float]:
    """Forward simulation of eq. 1 with the planned force and a sampled computed-torque tracking law.

    Every ``1 / rate_hz`` seconds (a digital controller, zero-order hold in between):
    ``a_cmd = a_ref + 2 zeta wn (u_ref - u) + wn^2 e`` (zeta = 1; e = [attitude error rotation vector;
    theta_ref - theta]) mapped through the exact CoM-frame dynamics to ``[n0; tau_m]`` and saturated at
    the limits; the force is Step 1's, open loop. It shows whether the plan can be *followed* on the real
    dynamics within the actuator limits. Returns (t [k], x [k x dim], largest commanded control as a
    fraction of its limit, before saturation, and the share of control samples at which a command was
    saturated). It starts from s0 at maneuver time ``t_begin``. ``orbit``: the relative orbital dynamics (and
    drag) on the chaser's CoM, as in :func:`simulate`; the tracking law does not know them (they do not act on the
    internal motion; the CoM is open loop).

    Each control interval (0.1 s of smooth dynamics at 10 Hz) is integrated by scipy's RK45 under error
    control at ``rtol``: one 6-stage step usually meets it, where DOP853 spends 12 (same results to
    ~1e-10 on the paper scenario, 25 % less time).
    """
    data = model.new_data()
    n = model.n
    kp, kd = natural_frequency**2, 2.0 * natural_frequency
    peak = 0.0
    saturated = 0
    samples = np.arange(t_begin, t_end, 1.0 / rate_hz)
    inner = controls.f_knots[(controls.f_knots > t_begin) & (controls.f_knots < t_end)]
    knots = np.unique(np.concatenate([samples, inner, [t_end]]))
    x = state_vector(s0)
    ts, xs = [t_begin], [x.copy()]
    n0 = np.zeros(3)
    tm = np.zeros(n)
    next_sample = 0
    for a, b in zip(knots[:-1], knots[1:], strict=True):
        if next_sample < len(samples) and a >= samples[next_sample] - 1e-12:
            next_sample += 1
            s = chaser_state(x, n)
            assert s.u is not None
            q_r, w_r, th_r, um_r, a_r = ref.at(a)
            dq = cv.quat_mul(q_r, cv.quat_conj(s.q0))
            if dq[3] < 0:
                dq = -dq
            e = np.concatenate([2.0 * dq[:3], th_r - s.theta])
            de = np.concatenate([w_r, um_r]) - s.u[3:]
            Hb, cb, K = reduced_terms(model, data, s.q0, s.theta, s.u[3:])
            tau = Hb @ (a_r + kd * de + kp * e) + cb + K @ controls.force(a)
            n0, tm = tau[:3], tau[3:]
            nn = float(np.linalg.norm(n0))
            frac = max(nn / n0_max, float(np.max(np.abs(tm) / tau_max)))
            peak = max(peak, frac)
            saturated += frac > 1.0
            if nn > n0_max:
                n0 = n0 * (n0_max / nn)
            tm = np.clip(tm, -tau_max, tau_max)
        f0 = controls.force(0.5 * (a + b))

        def rhs(t: float, y: Array, f0: Array = f0, n0: Array = n0, tm: Array = tm) -> Array:
            return forward_rhs(model, data, y, f0, n0, tm, None if orbit is None else orbit.field(t))

        sol = solve_ivp(rhs, (a, b), x, method="RK45", rtol=rtol, atol=rtol * 1e-3, first_step=b - a)
        if not sol.success:
            raise RuntimeError(f"tracking simulation failed at t={a:.3f}: {sol.message}")
        x = sol.y[:, -1].copy()
        x[3:7] /= np.linalg.norm(x[3:7])
        ts.append(b)
        xs.append(x.copy())
    return np.asarray(ts), np.asarray(xs), peak, saturated / max(len(samples), 1)
