"""Navigation: motion-capture pose + fibre-optic gyro fused by a discrete Kalman filter; joint encoders.

Sensor models (noise levels in :class:`~capdet_mc.experiment.config.NavigationConfig`, defaults stated there):

* motion capture (VICON): each vehicle's table position and yaw, white Gaussian noise, every control sample;
* gyro (KVH DSP-3000 class): yaw rate + bias + white noise; the bias starts at a draw of ``gyro_bias_deg_s`` and
  walks by ``gyro_bias_walk_deg_s`` per sqrt(s);
* joint encoders: the angle quantised to the resolution (Table 2: 150'', 317'' for joint 3).

Filters (linear, one state-space model each, discrete at the control period dt):

* pose filter, state ``[X, Y, psi, X_dot, Y_dot, psi_dot, b_gyro]``: a white-noise acceleration model per axis
  (``Q = s^2 [[dt^3/3, dt^2/2], [dt^2/2, dt]]``), a random-walk gyro bias; measurements ``[X, Y, psi,
  psi_dot + b]``. The yaw innovation is wrapped to [-pi, pi).
* encoder filter per joint, state ``[theta, theta_dot]``: the same acceleration model; the quantisation as
  white noise of variance ``resolution^2 / 12``.

Filters start from the truth plus an error drawn from their steady-state covariance (the converged state of the
pre-maneuver station keeping, which is not simulated).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are

from .config import NavigationConfig
from .planar import wrap

Array = NDArray[np.float64]

ARCSEC = np.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class LinearModel:
    """x[k+1] = F x[k] + w, w ~ N(0, Q); z[k] = H x[k] + v, v ~ N(0, R). angle_rows: measurement rows that are
    angles (innovations wrapped); angle_states: state entries that are angles (errors wrapped)."""

    F: Array
    Q: Array
    H: Array
    R: Array
    angle_rows: tuple[int, ...] = ()
    angle_states: tuple[int, ...] = ()

    def steady_state(self) -> tuple[Array, Array]:
        """(prior P, posterior P) of the steady-state filter (discrete Riccati equation)."""
        P = solve_discrete_are(self.F.T, self.H.T, self.Q, self.R)
        S = self.H @ P @ self.H.T + self.R
        K = P @ self.H.T @ np.linalg.inv(S)
        post = (np.eye(len(P)) - K @ self.H) @ P
        return P, 0.5 * (post + post.T)


def wiener_pair(dt: float, s: float) -> tuple[Array, Array]:
    """(F, Q) [2 x 2] of a position / rate pair driven by white acceleration of PSD s^2."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = s * s * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    return F, Q


def pose_model(dt: float, nav: NavigationConfig) -> LinearModel:
    """Pose + gyro filter model of one FSS (state and measurements in the module docstring)."""
    F = np.eye(7)
    Q = np.zeros((7, 7))
    for i, s in ((0, nav.accel_sigma), (1, nav.accel_sigma), (2, np.deg2rad(nav.angular_accel_sigma_deg_s2))):
        Fi, Qi = wiener_pair(dt, s)
        idx = np.ix_([i, i + 3], [i, i + 3])
        F[idx] = Fi
        Q[idx] = Qi
    Q[6, 6] = np.deg2rad(nav.gyro_bias_walk_deg_s) ** 2 * dt
    H = np.zeros((4, 7))
    H[0, 0] = H[1, 1] = H[2, 2] = 1.0
    H[3, 5] = H[3, 6] = 1.0
    R = np.diag(
        [
            nav.mocap_position_sigma**2,
            nav.mocap_position_sigma**2,
            np.deg2rad(nav.mocap_yaw_sigma_deg) ** 2,
            np.deg2rad(nav.gyro_noise_deg_s) ** 2,
        ]
    )
    return LinearModel(F, Q, H, R, angle_rows=(2,), angle_states=(2,))


def encoder_model(dt: float, resolution: float, accel_sigma: float) -> LinearModel:
    """Encoder filter model of one joint: resolution (rad), white angular acceleration PSD accel_sigma^2."""
    F, Q = wiener_pair(dt, accel_sigma)
    return LinearModel(F, Q, np.array([[1.0, 0.0]]), np.array([[resolution**2 / 12.0]]))


class KalmanFilter:
    """Discrete Kalman filter of a :class:`LinearModel`: ``predict()`` then ``update(z)`` once per sample."""

    def __init__(self, model: LinearModel, x0: Array, P0: Array) -> None:
        self.m = model
        self.x = np.asarray(x0, float).copy()
        self.P = np.asarray(P0, float).copy()
        self._I = np.eye(len(self.x))

    def predict(self) -> None:
        self.x = self.m.F @ self.x
        self.P = self.m.F @ self.P @ self.m.F.T + self.m.Q

    def update(self, z: Array) -> Array:
        """Measurement update; returns the innovation."""
        H, R = self.m.H, self.m.R
        y = np.asarray(z, float) - H @ self.x
        for r in self.m.angle_rows:
            y[r] = float(wrap(y[r]))
        S = H @ self.P @ H.T + R
        K = np.linalg.solve(S, H @ self.P).T
        self.x = self.x + K @ y
        for i in self.m.angle_states:
            self.x[i] = float(wrap(self.x[i]))
        A = self._I - K @ H
        self.P = A @ self.P @ A.T + K @ R @ K.T  # Joseph form
        return y

    def error(self, truth: Array) -> Array:
        e = self.x - np.asarray(truth, float)
        for i in self.m.angle_states:
            e[i] = float(wrap(e[i]))
        return e

    def nees(self, truth: Array) -> float:
        """Normalised estimation error squared e^T P^-1 e against the true state."""
        e = self.error(truth)
        return float(e @ np.linalg.solve(self.P, e))


def start_filter(model: LinearModel, truth: Array, rng: np.random.Generator) -> KalmanFilter:
    """A filter at its steady-state posterior covariance, its estimate the truth plus a draw from it."""
    _, P = model.steady_state()
    x0 = np.asarray(truth, float) + rng.multivariate_normal(np.zeros(len(P)), P)
    for i in model.angle_states:
        x0[i] = float(wrap(x0[i]))
    return KalmanFilter(model, x0, P)


class PoseSensors:
    """Motion capture + gyro of one FSS. ``measure(X, Y, psi, psi_dot) -> z [4]``: the bias takes one random-walk
    step, then the sample is taken (so the sample of step k carries bias b_k = b_(k-1) + w_k, as the filter models)."""

    def __init__(self, nav: NavigationConfig, dt: float, rng: np.random.Generator) -> None:
        self.rng = rng
        self.sig = np.array(
            [nav.mocap_position_sigma, nav.mocap_position_sigma, np.deg2rad(nav.mocap_yaw_sigma_deg), np.deg2rad(nav.gyro_noise_deg_s)]
        )
        self.bias = float(rng.normal(0.0, np.deg2rad(nav.gyro_bias_deg_s))) if nav.gyro_bias_deg_s > 0 else 0.0
        self.walk = np.deg2rad(nav.gyro_bias_walk_deg_s) * np.sqrt(dt)

    def measure(self, X: float, Y: float, psi: float, rate: float) -> Array:
        self.bias += self.walk * float(self.rng.normal())
        z = np.array([X, Y, psi, rate + self.bias]) + self.sig * self.rng.normal(size=4)
        z[2] = float(wrap(z[2]))
        return z


class Encoders:
    """Joint encoders: ``measure(theta [n]) -> theta quantised to the resolution [n]``."""

    def __init__(self, resolution: Array) -> None:
        self.res = np.asarray(resolution, float)

    def measure(self, theta: Array) -> Array:
        return np.round(np.asarray(theta, float) / self.res) * self.res


class VehicleNavigation:
    """One FSS's navigation: pose sensors + pose filter, and (chaser) encoders + one encoder filter per joint.

    ``step(X, Y, psi, psi_dot, theta)`` measures the truth and updates; ``pose()`` -> (q_est [3], v_est [3]) and
    ``joints()`` -> (theta_est [n], rate_est [n]).
    """

    def __init__(
        self,
        nav: NavigationConfig,
        dt: float,
        rng: np.random.Generator,
        truth_pose: Array,
        truth_rate: Array,
        theta: Array | None = None,
        theta_dot: Array | None = None,
    ) -> None:
        self.sensors = PoseSensors(nav, dt, rng)
        self.pose_filter = start_filter(pose_model(dt, nav), np.concatenate([truth_pose, truth_rate, [self.sensors.bias]]), rng)
        self.joint_filters: list[KalmanFilter] = []
        self.encoders: Encoders | None = None
        if theta is not None:
            res = np.asarray(nav.encoder_resolution_arcsec, float) * ARCSEC
            if len(res) != len(theta):
                raise ValueError(f"{len(res)} encoder resolutions for {len(theta)} joints")
            self.encoders = Encoders(res)
            acc = np.deg2rad(nav.joint_accel_sigma_deg_s2)
            dots = np.zeros(len(theta)) if theta_dot is None else np.asarray(theta_dot, float)
            self.joint_filters = [
                start_filter(encoder_model(dt, r, acc), np.array([th, td]), rng) for r, th, td in zip(res, theta, dots, strict=True)
            ]

    def step(self, X: float, Y: float, psi: float, psi_dot: float, theta: Array | None = None) -> None:
        f = self.pose_filter
        f.predict()
        f.update(self.sensors.measure(X, Y, psi, psi_dot))
        if theta is not None and self.encoders is not None:
            z = self.encoders.measure(theta)
            for jf, zj in zip(self.joint_filters, z, strict=True):
                jf.predict()
                jf.update(np.array([zj]))

    def pose(self) -> tuple[Array, Array]:
        x = self.pose_filter.x
        return x[:3].copy(), x[3:6].copy()

    def joints(self) -> tuple[Array, Array]:
        return (np.array([f.x[0] for f in self.joint_filters]), np.array([f.x[1] for f in self.joint_filters]))

    @property
    def gyro_bias(self) -> float:
        return float(self.pose_filter.x[6])
