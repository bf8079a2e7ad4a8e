"""The chaser: a serial manipulator on a free-flying base, from URDF, with Pinocchio.

:class:`ChaserModel` is immutable (Pinocchio's ``model``, masses, limits, reach); every call
takes a :class:`ChaserState` and a per-call work buffer ``data = model.new_data()``, and
returns quantities in the paper's coordinates (inertial, ``u = [r0_dot; w0; u_m]``; see
:mod:`capdet_mc.model.conventions`, the only place that converts from Pinocchio's).

SPART's convention: the URDF root link is the base; fixed joints are merged into their parent
(so the paper chaser's base is the 100 kg cube plus the 5 kg post, 105 kg, Table 1).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..config import ChaserConfig, ConfigError, LimitsConfig
from . import conventions as cv

Array = NDArray[np.float64]


@contextmanager
def quiet_stderr() -> Iterator[None]:
    """Silence file descriptor 2 (C libraries) for the duration; our own message follows."""
    import os
    import sys

    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # stderr replaced (e.g. pytest capture)
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def default_urdf_path() -> Path:
    return Path(str(resources.files("capdet_mc") / "data" / "sc_3dof.urdf"))


@dataclass(frozen=True)
class ChaserState:
    """Kinematic state: r0 (base-link origin, inertial [3]), q0 (xyzw [4]), theta [n], u [6+n]."""

    r0: Array
    q0: Array
    theta: Array
    u: Array | None = None

    @cached_property
    def R0(self) -> Array:
        return cv.quat_to_matrix(self.q0)

    def q_pin(self) -> Array:
        return cv.pin_configuration(self.r0, self.q0, self.theta)


@dataclass(frozen=True)
class Dynamics:
    """Multibody quantities at one state, paper coordinates.

    H: generalised inertia [(6+n) x (6+n)] (eq. 1, 4); c: convective forces C u [6+n];
    A: momentum map [6 x (6+n)], ``[p_c; h_c] = A u`` with h_c about the chaser CoM (eq. 6);
    J_e: end-effector twist Jacobian [6 x (6+n)], ``[r_e_dot; w_e] = J_e u`` (eq. 31, J0 = J_e[:, :6],
    Jm = J_e[:, 6:]); J_c: CoM Jacobian [3 x (6+n)] (eq. 58); r_c, r_e: CoM and end-effector [3];
    lever: base CoM minus base-link origin [3]. All inertial.
    """

    H: Array
    c: Array
    A: Array
    J_e: Array
    J_c: Array
    r_c: Array
    r_e: Array
    lever: Array


@dataclass(frozen=True)
class ChaserModel:
    """Immutable chaser model. Build with :meth:`from_config` or :meth:`from_urdf`."""

    pin_model: pin.Model
    urdf_path: Path
    ee_frame: int
    ee_link: str
    joint_names: tuple[str, ...]
    mass: float
    base_mass: float
    joint_min: Array
    joint_max: Array
    continuous: NDArray[np.bool_]
    joint_torque_max: Array
    link_masses: Array = field(repr=False)
    base_lever_b: Array = field(repr=False)  # base CoM minus base-link frame origin, base frame [3]

    @property
    def n(self) -> int:
        return self.pin_model.nv - 6

    def new_data(self) -> pin.Data:
        return self.pin_model.createData()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_urdf(
        cls,
        urdf: str | Path | None = None,
        ee_link: str = "Link_EE",
        limits: LimitsConfig | None = None,
    ) -> ChaserModel:
        path = Path(urdf) if urdf is not None else default_urdf_path()
        if not path.is_file():
            raise ConfigError(f"{path}: no such URDF file")
        try:
            with quiet_stderr():  # urdfdom prints its parse errors on the C-level stderr
                model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
        except (RuntimeError, ValueError) as e:
            msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise ConfigError(f"{path}: not a valid URDF ({msg})") from None
        if model.nq != model.nv + 1:
            raise ConfigError(f"{path}: only revolute/prismatic joints are supported (found a joint with nq != nv)")
        if not model.existFrame(ee_link):
            raise ConfigError(f"{path}: field 'chaser.end_effector_link': no link named '{ee_link}'")
        n = model.nv - 6
        if n < 1:
            raise ConfigError(f"{path}: the URDF has no movable joint")
        names = tuple(model.names[i] for i in range(2, model.njoints))
        lo = np.array(model.lowerPositionLimit[7:], dtype=float)
        hi = np.array(model.upperPositionLimit[7:], dtype=float)
        tau = np.array(model.effortLimit[6:], dtype=float)
        if limits is not None:
            if limits.joint_min is not None:
                if len(limits.joint_min) != n:
                    raise ConfigError(f"limits.joint_min: expected {n} values (one per joint), got {len(limits.joint_min)}")
                lo = np.array(limits.joint_min, float)
            if limits.joint_max is not None:
                if len(limits.joint_max) != n:
                    raise ConfigError(f"limits.joint_max: expected {n} values (one per joint), got {len(limits.joint_max)}")
                hi = np.array(limits.joint_max, float)
            if limits.joint_torque_max is not None:
                t = limits.joint_torque_max
                t = [t] * n if isinstance(t, float | int) else list(t)
                if len(t) != n:
                    raise ConfigError(f"limits.joint_torque_max: expected {n} values, got {len(t)}")
                tau = np.array(t, float)
        if np.any(lo > hi):
            raise ConfigError(f"{path}: joint lower limit above upper limit")
        # A joint whose range spans a full turn is continuous (wrapped): Table 1's Joint_1 (+-pi)
        # would otherwise sit exactly on its limit in the grasp configuration (-pi).
        continuous = (hi - lo) >= 2 * np.pi - 1e-9
        if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
            raise ConfigError(f"{path}: every movable joint needs a positive finite effort (or set limits.joint_torque_max)")
        masses = np.array([model.inertias[i].mass for i in range(1, model.njoints)], dtype=float)
        model.gravity = pin.Motion.Zero()  # orbital free-flyer, gravity neglected (assumption A.2)
        return cls(
            pin_model=model,
            urdf_path=path.resolve(),
            ee_frame=model.getFrameId(ee_link),
            ee_link=ee_link,
            joint_names=names,
            mass=float(masses.sum()),
            base_mass=float(masses[0]),
            joint_min=lo,
            joint_max=hi,
            continuous=continuous,
            joint_torque_max=tau,
            link_masses=masses,
            base_lever_b=np.array(model.inertias[1].lever, dtype=float),
        )

    @classmethod
    def from_config(cls, chaser: ChaserConfig, limits: LimitsConfig) -> ChaserModel:
        m = cls.from_urdf(chaser.urdf, chaser.end_effector_link, limits)
        for fname in ("initial_joints", "grasp_joints"):
            if len(getattr(chaser, fname)) != m.n:
                raise ConfigError(f"chaser.{fname}: expected {m.n} joint angles, got {len(getattr(chaser, fname))}")
        if chaser.initial_joint_rates is not None and len(chaser.initial_joint_rates) != m.n:
            raise ConfigError(f"chaser.initial_joint_rates: expected {m.n} joint rates, got {len(chaser.initial_joint_rates)}")
        return m

    # ------------------------------------------------------------------ quantities
    def dynamics(self, data: pin.Data, s: ChaserState) -> Dynamics:
        """All multibody quantities at state s (see :class:`Dynamics`)."""
        model = self.pin_model
        q = s.q_pin()
        R0 = s.R0
        u = s.u if s.u is not None else np.zeros(6 + self.n)
        v = cv.pin_velocity(R0, u)
        pin.computeAllTerms(model, data, q, v)  # M (upper), nle (gravity zero below), J, com, Jcom
        M = symmetric(data.M)
        T = cv.velocity_transform(R0, self.n)
        c = cv.paper_convective(M, data.nle.copy(), R0, u)  # gravity is zero in the model
        pin.updateFramePlacements(model, data)
        J_ee = pin.getFrameJacobian(model, data, self.ee_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        Ag = data.Ag.copy()
        J_c = data.Jcom.copy()
        lever = R0 @ self.base_lever_b
        return Dynamics(
            H=cv.paper_inertia(M, R0),
            c=c,
            A=Ag @ T,
            J_e=J_ee @ T,
            J_c=J_c @ T,
            r_c=data.com[0].copy(),
            r_e=data.oMf[self.ee_frame].translation.copy(),
            lever=lever,
        )

    def com_motion(self, data: pin.Data, s: ChaserState) -> tuple[Array, Array]:
        """(r_c, r_c_dot): chaser CoM position and velocity, inertial [3] each (lean path)."""
        u = s.u if s.u is not None else np.zeros(6 + self.n)
        pin.centerOfMass(self.pin_model, data, s.q_pin(), cv.pin_velocity(s.R0, u))
        return data.com[0].copy(), data.vcom[0].copy()

    def state_from_com(self, data: pin.Data, r_c: Array, v_c: Array, q0: Array, theta: Array, ubar: Array) -> ChaserState:
        """The paper-convention state whose CoM is at r_c moving at v_c (inertial [3] each), with attitude q0 [4], joint
        angles theta [n] and u_bar = [w0; u_m] [3+n]: base-origin velocity = v_c minus the CoM velocity of u = [0; u_bar]."""
        c_rel, v_of_ubar = self.com_motion(data, ChaserState(np.zeros(3), q0, theta, np.concatenate([np.zeros(3), ubar])))
        return ChaserState(r_c - c_rel, q0, theta, np.concatenate([v_c - v_of_ubar, ubar]))

    def positions(self, data: pin.Data, s: ChaserState) -> tuple[Array, Array]:
        """(r_c, r_e): chaser CoM and end-effector point, inertial [3] each."""
        q = s.q_pin()
        pin.forwardKinematics(self.pin_model, data, q)
        pin.updateFramePlacements(self.pin_model, data)
        r_c = pin.centerOfMass(self.pin_model, data, q, False)
        return r_c.copy(), data.oMf[self.ee_frame].translation.copy()

    def ee_from_com_b(self, data: pin.Data, theta: Array) -> Array:
        """End-effector minus CoM in the base frame for joint angles theta, base frame [3]."""
        s = ChaserState(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.asarray(theta, float))
        r_c, r_e = self.positions(data, s)
        return r_e - r_c

    def com_from_base_b(self, data: pin.Data, theta: Array) -> Array:
        """Chaser CoM minus base-link origin in the base frame, base frame [3]."""
        s = ChaserState(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.asarray(theta, float))
        r_c, _ = self.positions(data, s)
        return r_c

    def reach(self, data: pin.Data, theta: Array) -> float:
        """Distance from the chaser CoM to the end-effector point at joint angles theta, m (lean path: the same
        Pinocchio quantities as :meth:`ee_from_com_b`, one forward kinematics pass)."""
        q = np.zeros(7 + self.n)
        q[6] = 1.0
        q[7:] = theta
        r_c = pin.centerOfMass(self.pin_model, data, q, False)
        r_e = pin.updateFramePlacement(self.pin_model, data, self.ee_frame).translation
        return float(np.linalg.norm(r_e - r_c))

    def max_reach(self, samples: int = 4000, seed: int = 0) -> float:
        """R_KO: the largest CoM to end-effector distance over the joint ranges (Sec. 4.1, Fig. 3B).

        Random search over the joint box followed by bounded local refinement from the best points.
        """
        from scipy.optimize import minimize

        data = self.new_data()
        lo = np.where(self.continuous, -np.pi, self.joint_min)
        hi = np.where(self.continuous, np.pi, self.joint_max)
        rng = np.random.default_rng(seed)
        pts = lo + (hi - lo) * rng.random((samples, self.n))
        corners = np.array(np.meshgrid(*[[a, 0.5 * (a + b), b] for a, b in zip(lo, hi, strict=True)])).reshape(self.n, -1).T
        pts = np.vstack([pts, corners]) if corners.shape[0] <= 3**7 else pts
        vals = np.array([self.reach(data, p) for p in pts])
        best = float(vals.max())
        for i in np.argsort(vals)[-5:]:
            res = minimize(lambda th: -self.reach(data, th), pts[i], bounds=list(zip(lo, hi, strict=True)), method="L-BFGS-B")
            best = max(best, -float(res.fun))
        return best


@lru_cache(maxsize=16)
def lower_triangle(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Indices of the strict lower triangle of an n x n matrix (cached)."""
    return np.tril_indices(n, -1)


def symmetric(M_upper: Array) -> Array:
    """Full symmetric matrix from Pinocchio's upper-triangular CRBA output (a copy)."""
    M = np.array(M_upper, dtype=float, copy=True)
    il = lower_triangle(M.shape[0])
    M[il] = M.T[il]
    return M


def wrap_to_range(theta: Array, model: ChaserModel, reference: Array) -> Array:
    """Continuous joints: the representative of theta nearest to reference (2 pi shifts only)."""
    out = np.array(theta, dtype=float, copy=True)
    k = np.round((reference - out) / (2 * np.pi))
    out[model.continuous] += 2 * np.pi * k[model.continuous]
    return out
