"""Step 1: system-wide translation of the chaser CoM (Sec. 4.1, Problem 1).

Direct transcription on N1 uniform nodes over [0, t_f]:

* dynamics: the exact zero-order-hold double integrator of eq. 45-48,
  ``x[n+1] = Phi x[n] + Psi f0[n]`` with ``x = [r_c; r_c_dot]``;
* cost (eq. 49): ``sum_n f0[n]^T W1 f0[n] dt``;
* ``|f0[n]| <= f0_max`` as an exact second-order cone (eq. 50);
* keep-out (eq. 51-53): linearised signed distance of the chaser sphere (radius ``R_KO`` before
  t_ps and ``R_KO^PS(t)`` after) to the rotating target, at the times of a :class:`KeepoutSchedule`
  (below);
* boundary conditions: initial state, eq. 21 and 23 at the last node.

Keep-out in continuous time (``guidance.step1.keepout: continuous``, the default). The paper imposes
eq. 52 at the nodes only; between nodes the sphere then cut into the target by up to 6.0 cm (median
0.9 cm; 39 Step 1 solutions, 1-10 deg/s, 5 samples each, t_f 90 s, N1 101), in 22 of them worst on the
interval that straddles t_ps (its nodes carry R_KO and the smaller R_KO^PS, while R_KO is in force until
t_ps), elsewhere by the chord of the CoM path, seen from the rotating target, cutting a corner of the
rounded keep-out set. Decision:

1. **Constraint times.** Eq. 52 is imposed at nodes 2..N1-1, at ``keepout_substeps`` (3) equally spaced
   times inside every node interval but the last, and at t_ps itself. Between nodes the CoM is exactly
   ``r_n + v_n tau + f_n tau^2 / 2m`` (the ZOH double integrator), linear in the node variables, so each
   extra time is one more linear row per convex piece, linearised about the previous iterate at that
   time and at the target's attitude there. The hull iteration (k = 2) uses the nodes and t_ps only:
   with every extra time, the hull's planes of a seed that crosses the hull turn too fast between
   neighbouring times and can leave no trajectory meeting them all (2 of those 50 maneuvers).
2. **Radius.** Each constraint time carries the largest radius in force on the two sub-intervals it
   bounds (eq. 51): R_KO on any sub-interval before t_ps (at t_ps itself the left limit, R_KO), the
   largest R_KO^PS(t) over a sub-interval after it (sampled at its ends and middle).
3. **Inflation by a chord bound.** Let p(t) = R_r(t)^T r_c(t) be the CoM in the target's body frame, and
   a sub-interval [a, b] with chord length ``L = |p(b) - p(a)|`` and largest deviation ``e`` of p(t)
   from the chord (at the same fraction of time). If both ends are at a distance >= R + delta from
   every convex piece, the chord stays at >= sqrt((R + delta)^2 - L^2 / 4) from each piece (for the
   nearest point s of a piece to a chord point c = (1 - l) p_a + l p_b:
   ``|c - s|^2 = (1 - l)|p_a - s|^2 + l |p_b - s|^2 - l (1 - l) L^2``), hence from their union, and,
   the distance being 1-Lipschitz, the path stays at >= that minus e. So
   ``delta = sqrt((R + e)^2 + L^2 / 4) - R`` per sub-interval keeps the sphere out between the
   constraint times. L and e are measured on the previous iterate (exact ZOH motion, target
   attitude propagated, 9 samples inside each sub-interval); at a converged solution they are the
   solution's own. On the sample above the largest delta applied was 8.6 mm (median 0.9 mm).
4. **The capture interval** [t_N1-1, t_f] keeps the paper's treatment: no extra times, no inflation,
   the capture node unconstrained. There the sphere R_KO^PS(t_f) touches the fixture's face by design
   (margin 0) and the margin's rate at t_f is the normal component of the end-effector's contact
   velocity mismatch (eq. 23-24 leave it free): when the end effector leaves the face at capture the
   margin is negative just before t_f whatever Step 1 does, and the motion over that last interval
   is fixed by the terminal state up to ``F_max dt^2 / 2m`` (2 cm). Extra times there made 1 of the 50
   maneuvers infeasible (8 deg/s) for an intrusion of 0.1 mm. What remains is measured: at most
   0.1 mm on the sample above, 0.24 mm on the 240 below.

With it, nothing intrudes between the nodes on the sample (largest depth on a 20-per-interval grid
< 1 um outside the capture interval), J1 rises by 0.7 % (median; at most 3.2 %, on a t_ps case) and
no maneuver changes status. On 240 more (t_f 80 and 100 s, nowait and wait, 1-10 deg/s, samples 10-15;
the node-only plans cut in by up to 4.9 cm): J1 +0.85 % (median; at most +11 %, a 3 deg/s plan of
J1 = 17 that cut in by 4.6 cm), one status change (10 deg/s: Step 1 reaches its 30-iteration cap, where
the node-only SCP had converged at 29; it converges at 34, J1 +1.8 %). Step 1 takes ~1.7x the time
of the node-only formulation (a maneuver ~1.1x, guidance only, 3 deg/s).
``keepout: nodes`` is the paper's formulation (nodes 2..N1-1, each node's own radius, no inflation).
Every solution reports ``keepout_intrusion``: the largest depth of the sphere in the target over a
fine grid (20 points per node interval, t_f included, the exact union-of-boxes distance).

SCP (Virgili-Llop et al. 2019): iteration 1 without keep-out (the seed), 2 against the convex
hull, from 3 on against every box; stop when ``|J_k - J_k-1| <= eps |J_k-1|`` (eq. 44) between two
box iterations. If the seed already meets every keep-out row it is the global optimum and the SCP
stops there.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..config import Step1Config
from ..model.keepout import Hull, signed_distances, union_signed_distance
from ..model.target import TargetModel
from .conic import Builder, SCPResult, Structure, make_subproblem

Array = NDArray[np.float64]

SUB_SAMPLES = 9  # samples inside each sub-interval for the chord bound (plus both ends; odd: the middle is one)
RADIUS_SAMPLES = 3  # samples of the radius in force per sub-interval (both ends included) for its sup
CHECK_PER_INTERVAL = 20  # fine grid of the reported keep-out intrusion, points per node interval


@dataclass(frozen=True)
class KeepoutSchedule:
    """Where Problem 1 imposes the keep-out and what it needs to bound the motion in between (module docstring).

    Constraint times t [K] (maneuver time, strictly inside (0, t_f)), their node interval [K] and offset tau [K]
    (s) into it, target attitude R_r [K x 3 x 3] and base radius [K] (m). The K + 1 sub-intervals between
    consecutive times of (0, t, t_f): sample times sub_t [K+1 x S] (both ends included), attitudes
    sub_R [K+1 x S x 3 x 3], sup of the radius in force sub_radius [K+1] (m) and whether the chord inflation
    applies, inflate [K+1]. coarse [K]: the time is a node or t_ps. The check grid: check_t [C], check_R [C x 3 x 3],
    check_radius [C] (radius in force).
    """

    t: Array
    interval: NDArray[np.intp]
    tau: Array
    R_r: Array
    radius: Array
    sub_t: Array
    sub_R: Array
    sub_radius: Array
    inflate: NDArray[np.bool_]
    coarse: NDArray[np.bool_]
    check_t: Array
    check_R: Array
    check_radius: Array

    @classmethod
    def build(cls, t_nodes: Array, t_ps: float, radius_at: Callable[[Array], Array], attitude_at: Callable[[Array], Array],
              mode: str = "continuous", substeps: int = 3) -> KeepoutSchedule:
        """The schedule of ``mode`` ('continuous' or 'nodes', see the module docstring) on nodes t_nodes [N].

        radius_at(t [k]) -> radius in force (eq. 51) [k], m, with R_KO^PS from t_ps on; attitude_at(t [k]) ->
        target attitude [k x 3 x 3]; both vectorised over maneuver times."""
        N = len(t_nodes)
        dt = np.diff(t_nodes)
        t_f, t_last = float(t_nodes[-1]), float(t_nodes[-2])
        tol = 1e-9 * t_f
        if mode == "nodes":
            pts = t_nodes[1:-1].copy()
        else:  # node intervals 1..N-2 get the extra times; the capture interval [t_N-1, t_f] none (docstring, point 4)
            frac = np.arange(substeps + 1) / (substeps + 1)
            pts = np.append((t_nodes[:-2, None] + dt[:-1, None] * frac).ravel()[1:], t_last)
            if 0.0 < t_ps < t_last - tol and np.min(np.abs(pts - t_ps)) > tol:
                pts = np.sort(np.append(pts, t_ps))
        interval = np.clip(np.searchsorted(t_nodes, pts + tol, side="right") - 1, 0, N - 2)
        tau = pts - t_nodes[interval]
        ends = np.concatenate([[t_nodes[0]], pts, [t_f]])
        sub_t = ends[:-1, None] + np.diff(ends)[:, None] * np.linspace(0.0, 1.0, SUB_SAMPLES + 2)  # [K+1 x S]
        rad_t = ends[:-1, None] + np.diff(ends)[:, None] * np.linspace(0.0, 1.0, RADIUS_SAMPLES)
        check_t = np.concatenate([(t_nodes[:-1, None] + dt[:, None] * np.arange(CHECK_PER_INTERVAL) / CHECK_PER_INTERVAL).ravel(),
                                  [t_f]])
        every_t, inverse = np.unique(np.concatenate([rad_t.ravel(), pts, check_t]), return_inverse=True)
        every_radius = radius_at(every_t)[inverse]  # one evaluation per distinct time
        rad_samples = every_radius[: rad_t.size].reshape(rad_t.shape)
        own = every_radius[rad_t.size : rad_t.size + len(pts)]
        check_radius = every_radius[rad_t.size + len(pts) :]
        # the radius in force on [a, b): R_KO before t_ps, so an end at t_ps counts for the sub-interval after it
        left_of_ps = ends[1:] <= t_ps + tol
        sub_radius = np.where(left_of_ps, rad_samples[:, :-1].max(axis=1), rad_samples.max(axis=1))
        sub_R = attitude_at(sub_t.ravel()).reshape(*sub_t.shape, 3, 3)
        if mode == "nodes":
            radius = own
            inflate = np.zeros(len(ends) - 1, bool)
        else:  # the sup over both neighbouring sub-intervals; the last time (t_N-1) its own radius on the right
            radius = np.maximum(sub_radius[:-1], np.append(sub_radius[1:-1], own[-1]))
            inflate = np.append(np.ones(len(ends) - 2, bool), False)  # the capture interval is not inflated
        coarse = (tau < tol) | (np.abs(pts - t_ps) < tol)
        return cls(pts, interval, tau, attitude_at(pts), radius, sub_t, sub_R, sub_radius, inflate, coarse, check_t,
                   attitude_at(check_t), check_radius)

    def radius_in_force(self, delta: Array) -> Array:
        """Radius each constraint time must clear, [K]: the base radius, or, with the chord inflation delta [K+1]
        (m) of the sub-intervals, the larger of its two sub-intervals' sup radius + delta where it applies."""
        infl = np.where(self.inflate, self.sub_radius + delta, -np.inf)
        return np.maximum(self.radius, np.maximum(infl[:-1], infl[1:]))


def zoh_positions(t_nodes: Array, r: Array, v: Array, f: Array, mass: float, t: Array) -> Array:
    """CoM positions at times t [k] of the exact ZOH double integrator from node states r, v [N x 3] and
    forces f [N-1 x 3] (eq. 45-47 inside an interval), inertial [k x 3]."""
    k = np.clip(np.searchsorted(t_nodes, t, side="right") - 1, 0, len(f) - 1)
    tau = (t - t_nodes[k])[:, None]
    return r[k] + v[k] * tau + f[k] * (0.5 * tau**2 / mass)


def chord_inflation(sched: KeepoutSchedule, t_nodes: Array, r: Array, v: Array, f: Array, mass: float) -> Array:
    """delta [K+1] (m) of every sub-interval (module docstring, point 3) for the motion (r, v, f) (0 where the
    inflation does not apply): ``sqrt((R + e)^2 + L^2 / 4) - R`` with L the body-frame chord length and e the
    largest deviation of the body-frame CoM path from it."""
    S = sched.sub_t.shape[1]
    p_in = zoh_positions(t_nodes, r, v, f, mass, sched.sub_t.ravel()).reshape(-1, S, 3)
    p = np.einsum("ksji,ksj->ksi", sched.sub_R, p_in)  # R_r^T r_c: body frame
    lam = np.linspace(0.0, 1.0, S)[None, :, None]
    chord = (1 - lam) * p[:, :1] + lam * p[:, -1:]
    e = np.linalg.norm(p - chord, axis=2).max(axis=1)
    L = np.linalg.norm(p[:, -1] - p[:, 0], axis=1)
    R = sched.sub_radius
    return np.where(sched.inflate, np.sqrt((R + e) ** 2 + 0.25 * L**2) - R, 0.0)


@dataclass(frozen=True)
class TranslationProblem:
    """Data of Problem 1. t [N]; radius [N] keep-out radius per node; R_r [N x 3 x 3] target attitude per node;
    keepout: the times where the keep-out is imposed (None: nodes 2..N-1 with the node's own radius)."""

    mass: float
    t: Array
    x_init: Array
    x_final: Array
    force_max: float
    radius: Array
    R_r: Array
    target: TargetModel
    keepout: KeepoutSchedule | None = None

    def schedule(self) -> KeepoutSchedule:
        """The keep-out schedule (the paper's, from the node data, when none was given)."""
        return self.keepout if self.keepout is not None else _node_schedule(self)


def _node_schedule(prob: TranslationProblem) -> KeepoutSchedule:
    """The paper's schedule from node data alone: nodes 2..N-1, their own radius, no inflation; check grid = nodes."""
    nodes = np.arange(1, len(prob.t) - 1)
    K = len(nodes)
    ends = np.concatenate([[0], nodes, [len(prob.t) - 1]])
    sub_t = np.stack([prob.t[ends[:-1]], prob.t[ends[1:]]], axis=1)
    sub_R = np.stack([prob.R_r[ends[:-1]], prob.R_r[ends[1:]]], axis=1)
    return KeepoutSchedule(prob.t[nodes], nodes.astype(np.intp), np.zeros(K), prob.R_r[nodes], prob.radius[nodes], sub_t,
                           sub_R, np.zeros(K + 1), np.zeros(K + 1, bool), np.ones(K, bool), prob.t, prob.R_r, prob.radius)


@dataclass
class TranslationResult(SCPResult):
    """Step 1's SCP outcome (see SCPResult). Arrays inertial: t [N]; r_c, v_c [N x 3] at the nodes;
    f0 [N-1 x 3] constant on [t[n], t[n+1]); min_keepout_margin (m) of the exact keep-out at nodes 2..N-1 (of the
    last solved iterate); for an optimal solution, keepout_intrusion (m, >= 0): the largest depth of the keep-out
    sphere in the target on the schedule's check grid (20 points per node interval, t_f included), and
    keepout_inflation (m): the largest chord inflation applied (module docstring)."""

    t: Array | None = None
    r_c: Array | None = None
    v_c: Array | None = None
    f0: Array | None = None
    min_keepout_margin: float | None = None
    keepout_intrusion: float | None = None
    keepout_inflation: float | None = None


def _transition(dt: float, mass: float) -> tuple[Array, Array]:
    """Phi [6 x 6], Psi [6 x 3] of eq. 47."""
    I3 = np.eye(3)
    Phi = np.block([[I3, dt * I3], [np.zeros((3, 3)), I3]])
    Psi = np.vstack([0.5 * dt**2 * I3, dt * I3]) / mass
    return Phi, Psi


class _Stage:
    """Structure of Problem 1 for one keep-out stage ('none', 'hull', 'pieces'), built once."""

    def __init__(self, prob: TranslationProblem, sched: KeepoutSchedule, points: NDArray[np.intp], n_pieces: int,
                 backend: str, facets: int, weight: float) -> None:
        N = len(prob.t)
        self.N = N
        self.n_pieces = n_pieces
        nx = 6 * N
        nz = nx + 3 * (N - 1)
        self.nz = nz
        B = Builder(nz)
        vals: list[Array] = []
        b: list[Array] = []
        xi = lambda n: 6 * n + np.arange(6)  # noqa: E731
        # --- zero cone: initial state, dynamics, terminal state
        r = B.add_rows(6)
        B.block(r + np.arange(6), xi(0))
        vals.append(np.ones(6))
        b.append(prob.x_init)
        # dynamics x[n+1] - Phi x[n] - Psi f[n] = 0 for all intervals at once (eq. 45-47)
        K = N - 1
        ks = np.arange(K)
        dts = np.diff(prob.t)
        Phi = np.zeros((K, 6, 6))
        Psi = np.zeros((K, 6, 3))
        for i in range(3):
            Phi[:, i, i] = Phi[:, 3 + i, 3 + i] = 1.0
            Phi[:, i, 3 + i] = dts
            Psi[:, i, i] = 0.5 * dts**2 / prob.mass
            Psi[:, 3 + i, i] = dts / prob.mass
        rows = B.add_rows(6 * K) + 6 * ks[:, None] + np.arange(6)  # [K x 6]
        B.block(rows, 6 * (ks[:, None] + 1) + np.arange(6))
        vals.append(np.ones(6 * K))
        B.block(np.repeat(rows[:, :, None], 6, axis=2), np.broadcast_to((6 * ks[:, None] + np.arange(6))[:, None, :], (K, 6, 6)))
        vals.append(-Phi.ravel())
        B.block(np.repeat(rows[:, :, None], 3, axis=2), np.broadcast_to((nx + 3 * ks[:, None] + np.arange(3))[:, None, :], (K, 6, 3)))
        vals.append(-Psi.ravel())
        b.append(np.zeros(6 * K))
        r = B.add_rows(6)
        B.block(r + np.arange(6), xi(N - 1))
        vals.append(np.ones(6))
        b.append(prob.x_final)
        n_zero = B.n_rows
        # --- non-negative cone: keep-out rows (time, piece) on r_c(t) = r_n + tau v_n + tau^2 / 2m f_n (exact ZOH)
        self.points = points  # indices of the schedule's times this stage constrains
        n_t = len(points)
        r0 = B.add_rows(n_t * n_pieces)
        self.ko_rows = r0 + np.arange(n_t * n_pieces)
        iv = np.repeat(sched.interval[points], n_pieces)
        tau = np.repeat(sched.tau[points], n_pieces)
        cols = np.concatenate([6 * iv[:, None] + np.arange(3), 6 * iv[:, None] + 3 + np.arange(3),
                               nx + 3 * iv[:, None] + np.arange(3)], axis=1)  # [rows x 9]: r_n, v_n, f_n
        coef = np.repeat(np.stack([np.ones_like(tau), tau, 0.5 * tau**2 / prob.mass], axis=1), 3, axis=1)  # [rows x 9]
        keep = np.ones(cols.shape, bool)
        keep[:, 3:] = (tau > 0)[:, None]  # a node's own row has entries on r_n only
        self._ko_entry_row = np.nonzero(keep)[0]  # entry -> keep-out row (row-major, as registered)
        self._ko_entry_coef = coef[keep]
        self._ko_entry_axis = np.tile(np.arange(3), 3)[np.nonzero(keep)[1]]
        self.ko_slice = B.block(self.ko_rows[self._ko_entry_row], cols[keep])
        vals.append(np.zeros(len(self._ko_entry_row)))
        b.append(np.zeros(len(self.ko_rows)))
        n_nonneg = B.n_rows - n_zero
        # --- second-order cones |f0[n]| <= f_max
        r = B.add_rows(4 * K) + 4 * ks[:, None]
        B.block(r + 1 + np.arange(3), nx + 3 * ks[:, None] + np.arange(3))
        vals.append(-np.ones(3 * K))
        b.append(np.tile([prob.force_max, 0.0, 0.0, 0.0], K))
        A_pat, perm = B.pattern()
        pdiag = np.zeros(nz)
        pdiag[nx:] = np.repeat(2.0 * weight * dts, 3)
        P = sp.triu(sp.diags(pdiag)).tocsc()
        self.values = np.concatenate(vals)
        self.b = np.concatenate(b)
        self.q = np.zeros(nz)
        st = Structure(nz, P, A_pat, perm, n_zero, n_nonneg, [4] * (N - 1))
        self.sub = make_subproblem(st, backend, facets)

    def set_keepout(self, d: Array, g: Array, r_ref: Array, radius: Array) -> None:
        """Linearised keep-out (eq. 52) at this stage's times: d + g.(r - r_ref) >= R  <=>
        -g.r + s = d - g.r_ref - R, with r = r_c(t) linear in the node variables. d [k x pieces], g [k x pieces x 3],
        r_ref [k x 3] (the previous iterate at those times), radius [k]."""
        gg = g.reshape(-1, 3)
        self.values[self.ko_slice] = -self._ko_entry_coef * gg[self._ko_entry_row, self._ko_entry_axis]
        rhs = d - np.einsum("kpj,kj->kp", g, r_ref) - radius[:, None]
        self.b[self.ko_rows] = rhs.reshape(-1)

    def unpack(self, z: Array) -> tuple[Array, Array, Array]:
        X = z[: 6 * self.N].reshape(self.N, 6)
        F = z[6 * self.N :].reshape(self.N - 1, 3)
        return X[:, :3].copy(), X[:, 3:].copy(), F.copy()


def solve_translation(prob: TranslationProblem, cfg: Step1Config, backend: str, facets: int = 32,
                      reference: tuple[Array, Array, Array] | None = None) -> TranslationResult:
    """Solve Problem 1 by SCP. Never raises for an ordinary outcome (see TranslationResult.status).

    ``reference = (r_c [N x 3], v_c [N x 3], f0 [N-1 x 3])`` at this problem's nodes (a re-plan's previous plan):
    the SCP starts with the box keep-out linearised about it, skipping the seed and hull iterations, which exist to
    find an admissible point (Virgili-Llop et al. 2019) that the plan in force already is."""
    t_start = time.perf_counter()
    res = TranslationResult(status="error", iterations=0, t=prob.t)
    hull = Hull.of(prob.target)
    n_box = len(prob.target.boxes)
    sched = prob.schedule()
    every = np.arange(len(sched.t))
    # the hull iteration constrains the nodes and t_ps only: with the extra times of every interval, the hull's
    # planes of a seed that crosses it (radial or nearest) turn too fast between neighbouring times and can leave
    # no trajectory that meets them all (2 of 50 maneuvers at 8 deg/s); the box iterations take every time
    points = {"none": every[:0], "hull": every[sched.coarse], "pieces": every}
    stages: dict[str, _Stage] = {}

    def stage(name: str) -> _Stage:
        if name not in stages:
            stages[name] = _Stage(prob, sched, points[name], {"none": 0, "hull": 1, "pieces": n_box}[name], backend, facets,
                                  cfg.weight)
        return stages[name]

    t, m = prob.t, prob.mass
    r_ref = delta = None
    first = 1
    if reference is not None:
        r_ref = zoh_positions(t, *reference, m, sched.t)
        delta = chord_inflation(sched, t, *reference, m)
        first = 3
    prev_cost = None
    for k in range(1, cfg.max_iter + 1):
        j = k + first - 1  # 1: seed, 2: hull, from 3: boxes
        name = "none" if j == 1 else ("hull" if j == 2 else "pieces")
        stg = stage(name)
        if name != "none":
            assert r_ref is not None and delta is not None
            p = stg.points
            d, g = signed_distances(prob.target, hull, name, r_ref[p], sched.R_r[p], cfg.interior_separation)
            stg.set_keepout(d, g, r_ref[p], sched.radius_in_force(delta)[p])
        out = stg.sub.solve(stg.values, stg.b, stg.q)
        if not res.record(out, k, f"step 1 iteration {k} ({name} keep-out)"):
            break
        r_c, v_c, f0 = stg.unpack(out.z)
        res.r_c, res.v_c, res.f0 = r_c, v_c, f0
        r_ref = zoh_positions(t, r_c, v_c, f0, m, sched.t)
        delta = chord_inflation(sched, t, r_c, v_c, f0, m)
        if name == "none":
            margin = union_signed_distance(prob.target, r_ref, sched.R_r) - sched.radius_in_force(delta)
            if margin.size == 0 or margin.min() >= 0.0:
                res.status = "optimal"
                res.message = "seed clears the keep-out zone: unconstrained optimum"
                break
        if prev_cost is not None and abs(out.cost - prev_cost) <= cfg.eps_rel * abs(prev_cost):  # two box iterations
            res.status = "optimal"
            break
        prev_cost = out.cost if name == "pieces" else None
    else:
        res.status = "not_converged"
        res.message = f"step 1: no convergence in {cfg.max_iter} iterations"
    if res.r_c is not None and delta is not None:
        _report_keepout(res, prob, sched, delta if res.status == "optimal" else None)
    res.solve_time = time.perf_counter() - t_start
    return res


def _report_keepout(res: TranslationResult, prob: TranslationProblem, sched: KeepoutSchedule, delta: Array | None) -> None:
    """The exact keep-out figures: margin at nodes 2..N-1 of the last solved iterate; intrusion on the check grid and
    the inflation applied of the returned solution (delta given, optimal only)."""
    assert res.r_c is not None and res.v_c is not None and res.f0 is not None
    margin = union_signed_distance(prob.target, res.r_c[1:-1], prob.R_r[1:-1]) - prob.radius[1:-1]
    res.min_keepout_margin = float(margin.min()) if margin.size else None
    if delta is None:
        return
    r_chk = zoh_positions(prob.t, res.r_c, res.v_c, res.f0, prob.mass, sched.check_t)
    depth = sched.check_radius - union_signed_distance(prob.target, r_chk, sched.check_R)
    res.keepout_intrusion = float(max(depth.max(), 0.0))
    res.keepout_inflation = float(delta.max()) if delta.size else 0.0
