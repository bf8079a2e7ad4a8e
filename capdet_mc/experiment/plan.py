"""A guidance solution as the testbed flies it: planarity check and the reference it gives the tracker.

A plan is a :class:`capdet_mc.solve.ManeuverResult` of the one guidance code path, solved in a
:class:`~capdet_mc.experiment.testbed.GuidanceFrame`. :class:`PlanReference` turns its trajectory table into
the planar (table-frame) reference of the tracker at any time:

* CoM: exact, from the tabulated CoM states and Step 1's zero-order-hold force (eq. 45-48). Step 1's knots
  are ``linspace(t_first_row, t_f, N1)``; its force on every knot interval is read from a row inside that
  interval (every Step 1 knot before t_ps is a row, and the pre-set samples are closer than the knots here);
  an interval without a row is an error.
* Base attitude, rate, joints: :class:`capdet_mc.verification.simulate.Reference` (rates linear between
  rows, joint angles the matching quadratic, attitude the midpoint rotation).
* Base CoM position and velocity from the CoM and the joint state through the planar model's CoM Jacobian.
* Feed-forward: :class:`capdet_mc.verification.simulate.Controls` (Step 1's force held on its knots, n0 and
  tau_m held before t_ps and linear after), mapped to the table frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..model.dynamics import zoh_index
from ..solve import ManeuverResult
from ..verification.simulate import Controls, Reference
from .planar import PlanarChaser
from .testbed import GuidanceFrame

Array = NDArray[np.float64]


def _cols(df: pd.DataFrame, prefix: str, names: str | list[str]) -> Array:
    return df[[f"{prefix}{c}" for c in names]].to_numpy(float)


def planarity(traj: pd.DataFrame, frame: GuidanceFrame) -> dict[str, float]:
    """How far a planned trajectory leaves the table's plane: largest base tilt (rad), |rc_z| (m), |w0_xy| (rad/s),
    |f0_z| (N)."""
    q0 = _cols(traj, "q0_", "xyzw")
    return {
        "tilt": float(np.max(frame.base_tilt(q0))),
        "rc_z": float(np.max(np.abs(traj["rc_z"].to_numpy()))),
        "w0_xy": float(np.max(np.hypot(traj["w0_x"].to_numpy(), traj["w0_y"].to_numpy()))),
        "f0_z": float(np.max(np.abs(traj["f0_z"].to_numpy()))),
    }


PLANAR_TOL = {"tilt": 1e-4, "rc_z": 1e-5, "w0_xy": 1e-5, "f0_z": 1e-5}


def planar_problem(traj: pd.DataFrame, frame: GuidanceFrame) -> str | None:
    """None when the plan stays in the table's plane (tolerances PLANAR_TOL), else one line saying where it leaves it."""
    p = planarity(traj, frame)
    bad = [f"{k} {v:.3g}" for k, v in p.items() if v > PLANAR_TOL[k]]
    return None if not bad else "the plan leaves the table's plane: " + ", ".join(bad)


@dataclass
class Plan:
    """One guidance solution in force: id, the maneuver time it was computed at, its frame, result, reference."""

    plan_id: int
    t_computed: float
    frame: GuidanceFrame
    result: ManeuverResult
    compute_time: float
    reference: PlanReference | None = None
    status: str = field(init=False)

    def __post_init__(self) -> None:
        self.status = str(self.result.summary.get("status"))

    @property
    def summary(self) -> dict[str, Any]:
        return self.result.summary


class PlanReference:
    """Planar reference of a feasible plan: ``state(t) -> (q [3+n], v [3+n])`` and ``controls(t) -> u [3+n]``.

    q = [X, Y, psi, theta] (base CoM on the table, base yaw, joints), v its rate, u = [F_X, F_Y, n, tau_m]
    (force at the base CoM in the table frame, base torque about the normal, joint torques): all as the
    nominal planar model (no wheel) ``model`` takes them.
    """

    def __init__(self, result: ManeuverResult, frame: GuidanceFrame, model: PlanarChaser) -> None:
        traj = result.trajectory
        if traj is None:
            raise ValueError("a plan without a trajectory has no reference")
        sm = result.summary
        n = model.n
        self.frame = frame
        self.model = model
        self.data = model.new_data()
        self.t = traj["t"].to_numpy(float)
        self.t_f = float(sm["t_f"])
        self.t_ps = float(sm["t_ps"])
        self.mass = float(sm["chaser_mass"])
        self.rc = _cols(traj, "rc_", "xyz")
        self.vc = _cols(traj, "vc_", "xyz")
        self.ko_radius = traj["ko_radius"].to_numpy(float)
        f_rows = _cols(traj, "f0_", "xyz")
        self.knots = np.linspace(self.t[0], self.t_f, int(sm["n1"]))
        self.f_knots = self._step1_force(f_rows)
        q0 = _cols(traj, "q0_", "xyzw")
        w0 = _cols(traj, "w0_", "xyz")
        theta = _cols(traj, "theta_", [str(j + 1) for j in range(n)])
        u_m = _cols(traj, "dtheta_", [str(j + 1) for j in range(n)])
        self.ref = Reference(self.t, q0, w0, theta, u_m)
        self._last = (q0[-1], w0[-1], theta[-1], u_m[-1])
        self.ctrl = Controls(self.knots, self.f_knots, self.t, _cols(traj, "n0_", "xyz"),
                             _cols(traj, "tau_", [str(j + 1) for j in range(n)]), t_hold_end=self.t_ps)

    def _step1_force(self, f_rows: Array) -> Array:
        k = zoh_index(self.knots, self.t, len(self.knots) - 1)
        out = np.full((len(self.knots) - 1, 3), np.nan)
        for i in range(len(self.knots) - 1):
            rows = np.flatnonzero((k == i) & (self.t < self.knots[i + 1] - 1e-12))
            if len(rows) == 0:
                raise ValueError(f"plan rows do not cover Step 1's knot interval [{self.knots[i]:.3f}, {self.knots[i + 1]:.3f}) s")
            vals = f_rows[rows]
            if np.max(np.abs(vals - vals[0])) > 1e-9 * max(1.0, float(np.abs(vals).max())):
                raise ValueError(f"Step 1's force is not constant on [{self.knots[i]:.3f}, {self.knots[i + 1]:.3f}) s")
            out[i] = vals[0]
        return out

    def com(self, t: float) -> tuple[Array, Array]:
        """Planned CoM position and velocity in G [3] each at maneuver time t (exact under the held force)."""
        t = min(max(float(t), self.t[0]), self.t_f)
        i = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))
        tt, r, v = float(self.t[i]), self.rc[i].copy(), self.vc[i].copy()
        while tt < t - 1e-12:
            k = int(zoh_index(self.knots, tt, len(self.f_knots)))
            t_next = min(t, float(self.knots[k + 1]))
            h = t_next - tt
            a = self.f_knots[k] / self.mass
            r = r + v * h + 0.5 * a * h * h
            v = v + a * h
            tt = t_next
        return r, v

    def state(self, t: float) -> tuple[Array, Array]:
        """Planar reference (q, v) at maneuver time t (see the class docstring)."""
        if t >= self.t[-1]:  # the planned capture state itself (Reference.at integrates the last interval's rates)
            q0, w0, th, um = self._last
        else:
            q0, w0, th, um, _ = self.ref.at(max(float(t), self.t[0]))
        psi = float(self.frame.base_yaw(q0))
        rc_g, vc_g = self.com(t)
        rc, vc = self.frame.point_to_table(rc_g), self.frame.vector_to_table(vc_g)
        q_int = np.concatenate([[0.0, 0.0, psi], th])
        com0, _, _ = self.model.points(self.data, q_int)  # CoM of the chaser with its base at the table origin
        v_int = np.concatenate([[0.0, 0.0, float(w0[2])], um])
        Jc = self.model.com_jacobian(self.data, q_int)[:, : 3 + self.model.n]
        q = np.concatenate([rc - com0, [psi], th])
        v = np.concatenate([vc - Jc @ v_int, [float(w0[2])], um])
        return q, v

    def controls(self, t: float) -> Array:
        """Feed-forward u = [F_X, F_Y, n, tau_m] at maneuver time t."""
        f0 = self.ctrl.force(t)
        n0, tau_m = self.ctrl.torques(t)
        return np.concatenate([self.frame.vector_to_table(f0), [float(n0[2])], tau_m])

    def keepout_radius(self, t: float, r_ko: float) -> float:
        """The keep-out radius the guidance imposed at t: R_KO before t_ps, the pre-set reach after (rows, linear)."""
        if t < self.t_ps:
            return r_ko
        return float(np.interp(t, self.t, self.ko_radius))
