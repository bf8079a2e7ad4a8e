"""Validated scenario configuration (chaser, target, limits, maneuver, guidance knobs).

A scenario is YAML; :func:`load_scenario` validates it with pydantic and turns every problem
into one :class:`ConfigError` line naming the file, the field and what was expected. Angles are
radians unless a field name ends in ``_deg`` / ``_deg_s``. The default scenario is the paper's
(Table 1), shipped as ``capdet_mc/data/paper.yaml``.
"""

from __future__ import annotations

import copy
import math
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator

Vec3 = tuple[float, float, float]


class ConfigError(Exception):
    """Bad user input: the message is one line naming the file, the field and what was expected."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ChaserConfig(_Strict):
    urdf: str | None = Field(None, description="URDF path; None = the shipped paper chaser")
    end_effector_link: str = "Link_EE"
    initial_distance: float = Field(10.0, gt=0, description="chaser CoM to target CoM at t = 0, m")
    initial_direction: Vec3 = Field((1.0, 0.0, 0.0), description="unit vector target CoM -> chaser CoM")
    initial_joints: list[float] = [math.pi, math.pi / 2, math.pi / 2]
    grasp_joints: list[float] = [-math.pi, math.pi / 4, -math.pi / 4]
    initial_attitude: tuple[float, float, float, float] | None = Field(
        None, description="base attitude at the start (x, y, z, w); None = manipulator side facing the target (Table 1)")
    initial_com_velocity: Vec3 = Field((0.0, 0.0, 0.0), description="CoM velocity at the start, inertial, m/s")
    initial_base_rate: Vec3 = Field((0.0, 0.0, 0.0), description="base angular velocity at the start, inertial, rad/s")
    initial_joint_rates: list[float] | None = Field(None, description="joint rates at the start, rad/s; None = at rest")
    keep_out_radius: float | None = Field(
        None, gt=0, description="R_KO, m; None = largest reach over the joint ranges"
    )

    @field_validator("initial_attitude")
    @classmethod
    def _unit_quat(cls, v: tuple[float, float, float, float] | None) -> tuple[float, float, float, float] | None:
        if v is not None and abs(float(np.linalg.norm(v)) - 1.0) > 1e-6:
            raise ValueError("must be a unit quaternion (x, y, z, w)")
        return v

    @field_validator("initial_direction")
    @classmethod
    def _unit(cls, v: Vec3) -> Vec3:
        n = float(np.linalg.norm(v))
        if n < 1e-9:
            raise ValueError("must be a non-zero 3-vector")
        return tuple(float(x) / n for x in v)  # type: ignore[return-value]


class BoxConfig(_Strict):
    center: Vec3
    half_extents: Vec3
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    @field_validator("half_extents")
    @classmethod
    def _positive(cls, v: Vec3) -> Vec3:
        if min(v) <= 0:
            raise ValueError("every half extent must be > 0 m")
        return v

    @field_validator("orientation")
    @classmethod
    def _quat(cls, v: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        n = float(np.linalg.norm(v))
        if abs(n - 1.0) > 1e-6:
            raise ValueError("must be a unit quaternion (x, y, z, w)")
        return v


def _default_boxes() -> list[BoxConfig]:
    # SPART's Simple_Spacecraft geometry: body 1.25 x 1.5 x 2 m, panels 0.25 x 3 x 1.5 m at y = +-2.25 m.
    return [
        BoxConfig(center=(0.0, 0.0, 0.0), half_extents=(0.625, 0.75, 1.0)),
        BoxConfig(center=(0.0, 2.25, 0.0), half_extents=(0.125, 1.5, 0.75)),
        BoxConfig(center=(0.0, -2.25, 0.0), half_extents=(0.125, 1.5, 0.75)),
    ]


class TargetConfig(_Strict):
    mass: float = Field(130.0, gt=0)
    inertia: list[list[float]] = [[98.54, 0.0, 0.0], [0.0, 54.84, 0.0], [0.0, 0.0, 72.55]]
    rate_deg_s: float = Field(5.0, ge=0, description="initial tumbling rate |omega_r(0)|, deg/s")
    attitude: tuple[float, float, float, float] | None = Field(
        None, description="initial attitude (x, y, z, w); None = random from the seed"
    )
    spin_axis: Vec3 | None = Field(None, description="initial inertial spin direction; None = random")
    grapple_point: Vec3 = (0.0, 0.0, 1.0)
    grapple_axis: Vec3 = (0.0, 0.0, 1.0)
    boxes: list[BoxConfig] = Field(default_factory=_default_boxes, min_length=1)

    @field_validator("inertia")
    @classmethod
    def _spd(cls, v: list[list[float]]) -> list[list[float]]:
        a = np.asarray(v, dtype=float)
        if a.shape != (3, 3):
            raise ValueError("must be a 3x3 matrix")
        if not np.allclose(a, a.T, atol=1e-9):
            raise ValueError("must be symmetric")
        ev = np.linalg.eigvalsh(a)
        if ev.min() <= 0:
            raise ValueError("must be positive definite")
        if ev.max() > ev.sum() - ev.max() + 1e-9:
            raise ValueError("principal moments violate the triangle inequality (not a rigid body)")
        return v

    @field_validator("grapple_axis", "spin_axis")
    @classmethod
    def _nonzero(cls, v: Vec3 | None) -> Vec3 | None:
        if v is not None and float(np.linalg.norm(v)) < 1e-9:
            raise ValueError("must be a non-zero 3-vector")
        return v


class LimitsConfig(_Strict):
    force_max: float = Field(6.25, gt=0, description="|f0| bound, N (eq. 50)")
    base_torque_max: float = Field(1.0, gt=0, description="|n0| bound, N m (eq. 78)")
    joint_torque_max: list[float] | float | None = Field(
        None, description="N m per joint; None = the URDF efforts"
    )
    joint_min: list[float] | None = Field(None, description="rad; None = the URDF limits")
    joint_max: list[float] | None = Field(None, description="rad; None = the URDF limits")
    base_rate_max_deg_s: float | None = Field(
        None, gt=0, description="|w0| bound, deg/s: enforced at Step 2's nodes, checked over the pre-set period; "
        "None = no bound (Table 1 has none)")

    # Field validators (not a model validator) so that errors are located at the field itself,
    # e.g. 'limits.joint_max', as ConfigError promises.
    @field_validator("joint_max")
    @classmethod
    def _ordered(cls, hi: list[float] | None, info: ValidationInfo) -> list[float] | None:
        lo = info.data.get("joint_min")
        if lo is not None and hi is not None:
            if len(lo) != len(hi):
                raise ValueError("joint_min and joint_max must have the same length")
            if any(a > b for a, b in zip(lo, hi, strict=True)):
                raise ValueError("joint_min must be <= joint_max for every joint")
        return hi

    @field_validator("joint_torque_max")
    @classmethod
    def _positive_torque(cls, t: list[float] | float | None) -> list[float] | float | None:
        if t is not None and any(x <= 0 for x in (t if isinstance(t, list) else [t])):
            raise ValueError("joint_torque_max must be > 0")
        return t


class ManeuverConfig(_Strict):
    t_f: float = Field(90.0, gt=0, description="maneuver duration, s")
    kind: Literal["capture_detumble", "capture_only"] = "capture_detumble"
    strategy: Literal["nowait", "wait"] = "nowait"
    wait_criterion: Literal["search", "u_m_f"] = Field(
        "search", description="wait: 'search' tries ranked start times until one solves (guidance.wait); "
        "'u_m_f' starts where the phi-grid |u_m^f| is smallest (the paper's rule, Sec. 4.4)")
    terminal_velocity: Literal["paper", "exact_linear"] = "paper"
    max_preset: float = Field(10.0, gt=0, description="largest pre-set period t_f - t_ps, s")
    capture_window_max: float = Field(300.0, gt=0, description="wait strategy: window cap, s")
    seed: int = Field(0, ge=0, description="root seed of the random target state")
    sample: int = Field(0, ge=0, description="sample index under the root seed")
    elapsed: float = Field(
        0.0, ge=0, description="maneuver time already elapsed, s: the chaser's initial state (chaser.initial_*) is at "
        "this time and the capture stays at t_f (re-planning a maneuver under way, Sec. 6.2); the target's state is "
        "given at the maneuver's start")

    @field_validator("elapsed")
    @classmethod
    def _before_capture(cls, v: float, info: ValidationInfo) -> float:
        t_f = info.data.get("t_f")
        if t_f is not None and v >= t_f:
            raise ValueError("must be < t_f")
        if v > 0 and info.data.get("strategy") == "wait":
            raise ValueError("a maneuver under way has started: strategy must be nowait")
        return v


class Step1Config(_Strict):
    """Knobs of the system-wide translation SCP (Problem 1)."""

    nodes: int = Field(101, ge=5)
    eps_rel: float = Field(1e-4, gt=0, description="stop when |J_k - J_k-1| <= eps_rel |J_k-1| (eq. 44)")
    max_iter: int = Field(30, ge=3)
    weight: float = Field(1.0, gt=0, description="W1 = weight * I3")
    interior_separation: Literal["radial", "nearest"] = Field(
        "radial", description="hull iteration: separating plane for seed nodes inside the hull (see keepout.py)")
    keepout: Literal["continuous", "nodes"] = Field(
        "continuous", description="keep-out between nodes too (extra times, t_ps, chord inflation; guidance/translation.py) "
        "or at the nodes only (the paper)")
    keepout_substeps: int = Field(3, ge=0, description="continuous keep-out: extra constraint times inside each node interval")


class Step2Config(_Strict):
    """Knobs of the internal re-configuration SCP (Problem 2)."""

    nodes: int = Field(101, ge=5)
    eps_rel: float = Field(0.02, gt=0, description="stop the SCP proper when |J_k - J_k-1| <= eps_rel |J_k-1| (eq. 44)")
    max_iter: int = Field(30, ge=2, description="most subproblems of the SCP proper (the polishing has its own cap)")
    rho_theta_deg: float = Field(0.5, gt=0, description="trust region on theta_m per node, L1, deg (eq. 61)")
    rho_omega_deg_s: float = Field(0.5, gt=0, description="trust region on w0 per node, L1, deg/s (eq. 62)")
    rho_omega_max_deg_s: float = Field(
        16.0, gt=0, description="largest w0 trust region: an infeasible subproblem is re-solved with the w0 trust "
        "region widened by rho_growth up to this (Table 1: rho_w0 >= 0.5 deg/s); = rho_omega_deg_s keeps it fixed")
    rho_growth: float = Field(4.0, gt=1, description="factor of each widening of the w0 trust region, and of each "
                              "shrinking back to rho_omega_deg_s in the iterations after it")
    weight: float = Field(1.0, gt=0, description="W2 = weight * I")
    defect_tol: float = Field(
        1e-6, gt=0, description="convergence: the true flow from every node under its held torque lands on the next "
        "node within this (max norm over attitude rad, joint angles rad, rates rad/s)")
    rk4_steps: int = Field(2, ge=1, description="least RK4 steps per interval of the shooting flow (Step 1 knots "
                           "inside an interval add steps)")
    rk4_max_step: float = Field(0.4, gt=0, description="longest RK4 step of the shooting flow, s")
    rk4_max_rotation_deg: float = Field(
        6.0, gt=0, description="RK4 steps short enough that the base turns by at most this per step, deg")
    polish_factor: float = Field(
        0.02, gt=0, lt=1, description="once the cost has converged, both trust regions shrink by this per iteration "
        "until the true flow meets the nodes within defect_tol")
    polish_iterations: int = Field(
        6, ge=1, description="most subproblems after the SCP proper (max_iter) for the polishing and any RK4 refinement")
    joint_path_safety: float = Field(
        1.25, ge=1, description="factor on the reference's acceleration spread in the joint-limit margin between nodes")

    @field_validator("rho_omega_max_deg_s")
    @classmethod
    def _max_above_start(cls, hi: float, info: ValidationInfo) -> float:
        lo = info.data.get("rho_omega_deg_s")
        if lo is not None and hi < lo:
            raise ValueError("rho_omega_max_deg_s must be >= rho_omega_deg_s")
        return hi


class WaitConfig(_Strict):
    """Knobs of the wait strategy (Sec. 4.4): the grid of candidate start times over the capture window and the
    search's budget (see capdet_mc.guidance.wait)."""

    samples: int = Field(61, ge=2, description="candidate start times, evenly spaced over the capture window")
    max_attempts: int = Field(6, gt=0, description="search: most candidates solved (each costs Step 1, the screen, "
                              "and Step 2 when Step 1 succeeds)")
    select: Literal["first", "min_cost"] = Field(
        "first", description="search: the first feasible start time in rank order, or the cheapest J1 among the "
        "feasible ones found within the budget")


class PhiAlignConfig(_Strict):
    """Choose the capture attitude's angle phi about the approach axis (Sec. 4.3) to bring a base-frame axis closest
    to an inertial direction, instead of the paper's smallest |u_m^f| (a planar arm's joint axis along a test
    table's normal: the smallest |u_m^f| of a planar arm stands its plane vertical)."""

    base_axis: Vec3 = Field(description="base-frame axis, unit")
    inertial_axis: Vec3 = Field(description="inertial direction, unit")

    @field_validator("base_axis", "inertial_axis")
    @classmethod
    def _unit3(cls, v: Vec3) -> Vec3:
        n = float(np.linalg.norm(v))
        if n < 1e-9:
            raise ValueError("must be a non-zero 3-vector")
        return tuple(float(x) / n for x in v)  # type: ignore[return-value]

    def vectors(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.base_axis, float), np.asarray(self.inertial_axis, float)


class GuidanceConfig(_Strict):
    backend: Literal["clarabel", "osqp", "ipopt"] = "clarabel"
    step1: Step1Config = Step1Config()
    step2: Step2Config = Step2Config()
    phi_samples: int = Field(72, ge=4, description="grid of the capture angle phi about the approach axis")
    phi_align: PhiAlignConfig | None = Field(None, description="phi by alignment instead of the smallest |u_m^f|")
    wait: WaitConfig = WaitConfig()
    polyhedron_facets: int = Field(32, ge=8, description="osqp: facets of the inscribed norm polyhedra")


class DragConfig(_Strict):
    """Differential drag of the verification simulations (Sec. 5.2): the target's drag, 1/2 rho Cd A v^2 along
    minus its orbital velocity, felt by a drag-free chaser (the worst case). Defaults: the paper's at 500 km."""

    density: float = Field(1e-11, gt=0, description="atmospheric density, kg/m^3")
    drag_coefficient: float = Field(2.2, gt=0, description="the target's C_d")
    area: float = Field(12.0, gt=0, description="the target's cross-section, m^2")
    target_mass: float | None = Field(None, gt=0, description="kg; None = target.mass")


class OrbitConfig(_Strict):
    """The target's circular orbit for the verification simulations (Sec. 5.2, assumption A.2): Clohessy-Wiltshire
    relative motion in the plan's inertial axes (capdet_mc/verification/orbit.py), optionally differential drag."""

    altitude_km: float = Field(gt=0, description="circular orbit altitude above the Earth's equatorial radius, km")
    normal: Vec3 = Field((0.0, 0.0, 1.0), description="orbit normal in the plan's inertial axes")
    radial: Vec3 = Field((1.0, 0.0, 0.0), description="radial (zenith) direction at maneuver start, plan axes; "
                         "its component along the normal is removed")
    drag: DragConfig | None = Field(None, description="differential drag; None = none")

    @field_validator("normal")
    @classmethod
    def _unit_normal(cls, v: Vec3) -> Vec3:
        n = float(np.linalg.norm(v))
        if n < 1e-9:
            raise ValueError("must be a non-zero 3-vector")
        return tuple(float(x) / n for x in v)  # type: ignore[return-value]

    @field_validator("radial")
    @classmethod
    def _radial_in_plane(cls, v: Vec3, info: ValidationInfo) -> Vec3:
        normal = info.data.get("normal")
        a = np.asarray(v, float)
        if normal is not None:
            a = a - float(a @ np.asarray(normal)) * np.asarray(normal)
        n = float(np.linalg.norm(a))
        if n < 1e-9 * max(float(np.linalg.norm(v)), 1.0):
            raise ValueError("must be a 3-vector not parallel to the orbit normal")
        return tuple(float(x) / n for x in a)  # type: ignore[return-value]


class VerifyConfig(_Strict):
    forward_simulation: bool = Field(True, description="verify on the full nonlinear dynamics (master switch)")
    open_loop: bool = Field(True, description="simulate eq. 1 open loop under the planned controls")
    closed_loop: bool = Field(True, description="simulate tracking of the plan with a computed-torque law (saturated)")
    tracking_bandwidth: float = Field(1.0, gt=0, description="closed loop: natural frequency of the tracking law, rad/s")
    control_rate_hz: float = Field(10.0, gt=0, description="closed loop: sample rate of the tracking law, Hz")
    rtol: float = Field(1e-7, gt=0, description="relative tolerance of the verification integrators")
    ee_tolerance: float = Field(0.01, gt=0, description="verified: tracking ends within this of the fixture, m")
    momentum_tolerance_rel: float = Field(
        0.01, gt=0, description="verified: simulated h_comb within this fraction of |h_r| of the planned h_comb")
    momentum_tolerance_abs: float = Field(
        1e-3, ge=0, description="verified: plus this absolute allowance, N m s (a target that does not tumble)")
    max_saturated_fraction: float = Field(
        0.05, ge=0, le=1, description="verified: largest share of tracking control samples with a saturated command")
    orbit: OrbitConfig | None = Field(
        None, description="relative orbital dynamics (and drag) in both simulations; None = none (assumption A.2)")


class PostCaptureConfig(_Strict):
    """The capture itself (Sec. 3.3), simulated after every feasible solve (:mod:`capdet_mc.verification.postcapture`).

    At t_f the gripper closes: the end-effector frame and the grapple fixture frame are joined by a stiff, damped
    6-DoF spring-damper, unstretched at the relative pose of the closing instant. The joints then decelerate to rest
    over ``deceleration_s`` and are held; the base is free (f0 = 0, n0 = 0); the combined body drifts for ``drift_s``.
    The contact defaults are our choice of a compliant gripper interface (1 cm under 100 N, 1 deg under 17 N m)
    with damping that gives every mode of the grasp a damping ratio of at least ~0.37 on the paper chaser and
    target (modes 0.75-5 Hz; the closing transient decays in ~0.5 s)."""

    enabled: bool = Field(True, description="simulate the grasp, the deceleration and the drift for a feasible solve")
    deceleration_s: float = Field(5.0, gt=0, description="joints from u_m(t_f) to rest in this time, s (Table 3)")
    profile: Literal["constant", "smooth"] = Field(
        "constant", description="deceleration profile: constant (Sec. 3.3) or smooth (half cosine: zero acceleration at both ends)")
    drift_s: float = Field(5.0, ge=0, description="free drift of the combined body after the deceleration, s")
    stiffness: float = Field(1.0e4, gt=0, description="grasp contact, translational stiffness, N/m")
    damping: float = Field(600.0, ge=0, description="grasp contact, translational damping, N s/m")
    rotational_stiffness: float = Field(1.0e3, gt=0, description="grasp contact, rotational stiffness, N m/rad")
    rotational_damping: float = Field(200.0, ge=0, description="grasp contact, rotational damping, N m s/rad")
    sample_hz: float = Field(
        100.0, gt=0, description="sampling of loads and histories, Hz (raised to 20 samples per period of the fastest contact mode)")
    coarse_sample_hz: float = Field(
        10.0, gt=0, description="sampling outside the closing and stopping transients (5 contact decay times each), Hz")
    rtol: float = Field(1e-7, gt=0, le=1e-4, description="relative tolerance of the integrator (RK45; atol = 0.1 rtol, SI)")


class Scenario(_Strict):
    name: str = "paper"
    chaser: ChaserConfig = ChaserConfig()
    target: TargetConfig = TargetConfig()
    limits: LimitsConfig = LimitsConfig()
    maneuver: ManeuverConfig = ManeuverConfig()
    guidance: GuidanceConfig = GuidanceConfig()
    verify: VerifyConfig = VerifyConfig()
    post_capture: PostCaptureConfig = PostCaptureConfig()


# --------------------------------------------------------------------------- loading
_DEG_FIELDS = {"rho_theta_deg", "rho_omega_deg_s", "rate_deg_s", "rk4_max_rotation_deg"}


def _convert_deg(data: Any, source: str = "<scenario>", prefix: str = "") -> Any:
    """Fields ``X_deg`` holding angles for a radian field ``X`` are converted here (YAML convenience)."""
    if isinstance(data, dict):
        out = {}
        for k, v in data.items():
            if isinstance(k, str) and k.endswith("_deg") and k not in _DEG_FIELDS:
                base = k[: -len("_deg")]
                try:
                    out[base] = np.deg2rad(np.asarray(v, dtype=float)).tolist() if v is not None else None
                except (TypeError, ValueError):
                    raise ConfigError(
                        f"{source}: field '{prefix}{k}': expected a number or a list of numbers (degrees)"
                    ) from None
            else:
                out[k] = _convert_deg(v, source, f"{prefix}{k}.")
        return out
    return data


def format_validation_error(source: str, err: ValidationError) -> str:
    """One line: file, dotted field, what was expected."""
    first = err.errors()[0]
    field = ".".join(str(p) for p in first["loc"]) or "(top level)"
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    extra = f" (and {len(err.errors()) - 1} more)" if len(err.errors()) > 1 else ""
    return f"{source}: field '{field}': {msg}{extra}"


def scenario_from_dict(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a scenario mapping; raises ConfigError with one line on any problem."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping at the top level, got {type(data).__name__}")
    try:
        return Scenario.model_validate(_convert_deg(data, source))
    except ValidationError as e:
        raise ConfigError(format_validation_error(source, e)) from None


def read_yaml(path: str | Path) -> Any:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such file")
    try:
        return yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}:{where} not valid YAML ({getattr(e, 'problem', e)})") from None


def default_scenario_path() -> Path:
    return Path(str(resources.files("capdet_mc") / "data" / "paper.yaml"))


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Load and validate a scenario YAML (None = the shipped paper scenario).

    A relative ``chaser.urdf`` is resolved against the scenario file's folder.
    """
    p = Path(path) if path is not None else default_scenario_path()
    data = read_yaml(p)
    sc = scenario_from_dict(data, str(p))
    if sc.chaser.urdf is not None and not Path(sc.chaser.urdf).is_absolute():
        urdf = (p.parent / sc.chaser.urdf).resolve()
        sc = sc.model_copy(update={"chaser": sc.chaser.model_copy(update={"urdf": str(urdf)})})
    return sc


def set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``data['a']['b'] = value`` for ``dotted = 'a.b'`` in a plain nested mapping."""
    parts = dotted.split(".")
    cur = data
    for part in parts[:-1]:
        nxt = cur.get(part)
        if not isinstance(nxt, dict):
            nxt = {}
            cur[part] = nxt
        cur = nxt
    cur[parts[-1]] = value


def with_overrides(sc: Scenario, overrides: dict[str, Any], source: str = "<overrides>") -> Scenario:
    """A new validated scenario with dotted-path overrides, e.g. ``{'maneuver.t_f': 80}``."""
    data = copy.deepcopy(sc.model_dump(mode="python"))
    for k, v in overrides.items():
        set_path(data, k, v)
    return scenario_from_dict(data, source)
