"""The target RSO: a torque-free rigid body with a grapple fixture and a box-union shape.

Its CoM is at rest at the inertial origin (eq. 15). Attitude and angular velocity follow Euler's
equations ``I w_dot_body = -w_body x I w_body`` with ``q_dot = 1/2 w (x) q`` (eq. 5), so for an
asymmetric inertia (Table 1) the angular velocity vector is *not* constant; the angular momentum
``h_r = R I_body R^T w`` (eq. 9) is.

The random initial state of sample ``i`` under root seed ``s`` is drawn from
``numpy.random.default_rng(SeedSequence(s, spawn_key=(i,)))``: attitude uniform on SO(3)
(``Rotation.random``), spin direction uniform on the sphere. Every (t_f, rate, strategy) cell
sees the same sample i, so comparisons between cells are paired.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from ..config import TargetConfig
from . import conventions as cv

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Box:
    """An oriented box in the target body frame: center [3], half extents [3], rotation [3 x 3]."""

    center: Array
    half_extents: Array
    rotation: Array

    def vertices(self) -> Array:
        """Corners in the target body frame, [8 x 3]."""
        s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        return self.center + (s * self.half_extents) @ self.rotation.T


@dataclass(frozen=True)
class TargetModel:
    """Immutable target: mass, body inertia [3 x 3], grapple point/axis (body [3]), boxes."""

    mass: float
    inertia_body: Array
    grapple_point_body: Array
    grapple_axis_body: Array
    boxes: tuple[Box, ...]

    @classmethod
    def from_config(cls, cfg: TargetConfig) -> TargetModel:
        axis = np.asarray(cfg.grapple_axis, float)
        return cls(
            mass=cfg.mass,
            inertia_body=np.asarray(cfg.inertia, float),
            grapple_point_body=np.asarray(cfg.grapple_point, float),
            grapple_axis_body=axis / np.linalg.norm(axis),
            boxes=tuple(
                Box(np.asarray(b.center, float), np.asarray(b.half_extents, float), Rotation.from_quat(b.orientation).as_matrix())
                for b in cfg.boxes
            ),
        )

    def angular_momentum(self, q: Array, w: Array) -> Array:
        """h_r = R I_body R^T w, inertial [3] (eq. 9), for attitude q (xyzw) and inertial w."""
        R = cv.quat_to_matrix(q)
        return R @ self.inertia_body @ R.T @ w

    def kinetic_energy(self, q: Array, w: Array) -> float:
        R = cv.quat_to_matrix(q)
        wb = R.T @ w
        return 0.5 * float(wb @ self.inertia_body @ wb)


def random_initial_state(root_seed: int, sample: int, rate: float) -> tuple[Array, Array]:
    """(q_r(0) xyzw [4], w_r(0) inertial [3]) of sample `sample` under `root_seed`, |w| = rate rad/s."""
    rng = np.random.default_rng(np.random.SeedSequence(int(root_seed), spawn_key=(int(sample),)))
    q = Rotation.random(random_state=rng).as_quat()
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    return q, rate * d


def initial_state(cfg: TargetConfig, root_seed: int, sample: int) -> tuple[Array, Array]:
    """Initial attitude and inertial angular velocity at the start of the capture window.

    Explicit ``attitude`` / ``spin_axis`` in the config override the random draw.
    """
    rate = np.deg2rad(cfg.rate_deg_s)
    q, w = random_initial_state(root_seed, sample, rate)
    if cfg.attitude is not None:
        q = np.asarray(cfg.attitude, float) / np.linalg.norm(cfg.attitude)
    if cfg.spin_axis is not None:
        a = np.asarray(cfg.spin_axis, float)
        w = rate * a / np.linalg.norm(a)
    return q, w


def _dense_table(sol: object) -> tuple[Array, Array, Array, Array, Array, str] | None:
    """The DOP853 dense output of an ascending ``OdeSolution`` as arrays (segment boundaries, each segment's t_old, h,
    y_old and coefficients F [S x 7 x n], the search side), or None when it is not laid out so (another scipy)."""
    try:
        parts = sol.interpolants  # type: ignore[attr-defined]
        if not sol.ascending or not all(type(p).__name__ == "Dop853DenseOutput" for p in parts):  # type: ignore[attr-defined]
            return None
        return (
            np.asarray(sol.ts_sorted, dtype=np.float64),  # type: ignore[attr-defined]
            np.array([p.t_old for p in parts]),
            np.array([p.h for p in parts]),
            np.array([p.y_old for p in parts]),
            np.array([p.F for p in parts]),
            str(sol.side),  # type: ignore[attr-defined]
        )
    except (AttributeError, TypeError, ValueError):
        return None


@dataclass(frozen=True)
class TargetMotion:
    """Torque-free motion of the target over [0, t_end], from its state at t = 0.

    ``state(t)`` returns (q xyzw [..., 4], w inertial [..., 3]) at times t (scalar or [k]).
    """

    model: TargetModel
    q_init: Array
    w_init: Array
    t_end: float
    _sol: object
    _dense: tuple[Array, Array, Array, Array, Array, str] | None = None  # see _dense_table

    @classmethod
    def propagate(cls, model: TargetModel, q0: Array, w0: Array, t_end: float, rtol: float = 1e-12) -> TargetMotion:
        Ib = model.inertia_body
        Ib_inv = np.linalg.inv(Ib)

        def rhs(_t: float, x: Array) -> Array:
            # Euler's equations I w_dot = -w x (I w) in the body frame; q_dot = 1/2 q (x) [wb; 0]
            wx, wy, wz = x[4:].tolist()
            hx, hy, hz = (Ib @ x[4:]).tolist()
            out = np.empty(7)
            out[:4] = 0.5 * cv.quat_mul(x[:4], np.array([wx, wy, wz, 0.0]))
            out[4:] = Ib_inv @ np.array([hy * wz - hz * wy, hz * wx - hx * wz, hx * wy - hy * wx])
            return out

        R = cv.quat_to_matrix(q0)
        x0 = np.concatenate([q0 / np.linalg.norm(q0), R.T @ w0])
        sol = solve_ivp(rhs, (0.0, max(t_end, 1e-9)), x0, method="DOP853", rtol=rtol, atol=rtol * 1e-2, dense_output=True)
        return cls(model, np.asarray(q0, float), np.asarray(w0, float), float(t_end), sol.sol, _dense_table(sol.sol))

    def _evaluate(self, t: Array) -> Array:
        """The dense output at times t [k] (inside [0, t_end]) -> [k x 7]: scipy's DOP853 interpolants evaluated for
        every time at once (the same segment choice and the same arithmetic as ``OdeSolution``'s, which loops over
        the segments), or through ``OdeSolution`` itself where its layout is not the one expected."""
        if self._dense is None:
            return self._sol(t).T  # type: ignore[operator]
        ts, t_old, h, y_old, F, side = self._dense
        seg = np.clip(np.searchsorted(ts, t, side="right" if side == "right" else "left") - 1, 0, len(h) - 1)
        x = ((t - t_old[seg]) / h[seg])[:, None]
        y = np.zeros((len(t), y_old.shape[1]))
        for i in range(F.shape[1]):
            y += F[seg, F.shape[1] - 1 - i]
            if i % 2 == 0:
                y *= x
            else:
                y *= 1 - x
        return y + y_old[seg]

    def state(self, t: float | Array) -> tuple[Array, Array]:
        t_arr = np.atleast_1d(np.asarray(t, float))
        x = self._evaluate(np.clip(t_arr, 0.0, self.t_end))
        q = x[:, :4] / np.linalg.norm(x[:, :4], axis=1, keepdims=True)
        R = cv.quat_to_matrix(q)
        w = np.einsum("kij,kj->ki", R, x[:, 4:])
        if np.ndim(t) == 0:
            return q[0], w[0]
        return q, w

    def grapple(self, t: float) -> tuple[Array, Array, Array]:
        """Grapple point r_g, its velocity (eq. 28) and the approach axis, inertial [3] each."""
        q, w = self.state(t)
        R = cv.quat_to_matrix(q)
        r_g = R @ self.model.grapple_point_body
        return r_g, np.cross(w, r_g), R @ self.model.grapple_axis_body
