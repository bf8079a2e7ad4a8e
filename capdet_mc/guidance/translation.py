"""Step 1: system-wide translation of the chaser CoM (Sec. 4.1, Problem 1).

Direct transcription on N1 uniform nodes over [0, t_f]:

* dynamics: the exact zero-order-hold double integrator of eq. 45-48,
  ``x[n+1] = Phi x[n] + Psi f0[n]`` with ``x = [r_c; r_c_dot]``;
* cost (eq. 49): ``sum_n f0[n]^T W1 f0[n] dt``;
* ``|f0[n]| <= f0_max`` as an exact second-order cone (eq. 50);
* keep-out (eq. 51-53): linearised signed distance of the chaser sphere (radius ``R_KO`` before
  t_ps and ``R_KO^PS(t)`` after) to the rotating target, at nodes 2..N1-1 (the first node is the
  fixed initial state; the last is the capture itself, where the end-effector touches the fixture
  by design);
* boundary conditions: initial state, eq. 21 and 23 at the last node.

SCP (Virgili-Llop et al. 2019): iteration 1 without keep-out (the seed), 2 against the convex
hull, from 3 on against every box; stop when ``|J_k - J_k-1| <= eps |J_k-1|`` (eq. 44) between two
box iterations. If the seed already clears the exact keep-out it is the global optimum and the
SCP stops there.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..config import Step1Config
from ..model.keepout import Hull, signed_distances, union_signed_distance
from ..model.target import TargetModel
from .conic import Builder, SCPResult, Structure, make_subproblem

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TranslationProblem:
    """Data of Problem 1. t [N]; radius [N] keep-out radius per node; R_r [N x 3 x 3] target attitude."""

    mass: float
    t: Array
    x_init: Array
    x_final: Array
    force_max: float
    radius: Array
    R_r: Array
    target: TargetModel


@dataclass
class TranslationResult(SCPResult):
    """Step 1's SCP outcome (see SCPResult). Arrays inertial: t [N]; r_c, v_c [N x 3] at the nodes;
    f0 [N-1 x 3] constant on [t[n], t[n+1]); min_keepout_margin (m) of the exact keep-out at nodes 2..N-1."""

    t: Array | None = None
    r_c: Array | None = None
    v_c: Array | None = None
    f0: Array | None = None
    min_keepout_margin: float | None = None


def _transition(dt: float, mass: float) -> tuple[Array, Array]:
    """Phi [6 x 6], Psi [6 x 3] of eq. 47."""
    I3 = np.eye(3)
    Phi = np.block([[I3, dt * I3], [np.zeros((3, 3)), I3]])
    Psi = np.vstack([0.5 * dt**2 * I3, dt * I3]) / mass
    return Phi, Psi


class _Stage:
    """Structure of Problem 1 for one keep-out stage ('none', 'hull', 'pieces'), built once."""

    def __init__(self, prob: TranslationProblem, n_pieces: int, backend: str, facets: int, weight: float) -> None:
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
        # --- non-negative cone: keep-out rows (node, piece), 3 entries each on r_c[node]
        self.ko_nodes = np.arange(1, N - 1)
        r0 = B.add_rows(len(self.ko_nodes) * n_pieces)
        self.ko_rows = r0 + np.arange(len(self.ko_nodes) * n_pieces)
        ko_r = np.repeat(self.ko_rows, 3)
        ko_c = (6 * np.repeat(self.ko_nodes, n_pieces)[:, None] + np.arange(3)).ravel()
        self.ko_slice = B.block(ko_r, ko_c)
        vals.append(np.zeros(ko_r.size))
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
        """Linearised keep-out (eq. 52): d + g.(r - r_ref) >= R  <=>  -g.r + s = d - g.r_ref - R."""
        nodes = self.ko_nodes
        gg = g[nodes]  # [k x pieces x 3]
        dd = d[nodes]
        rr = r_ref[nodes]
        self.values[self.ko_slice] = (-gg).reshape(-1)
        rhs = dd - np.einsum("kpj,kj->kp", gg, rr) - radius[nodes][:, None]
        self.b[self.ko_rows] = rhs.reshape(-1)

    def unpack(self, z: Array) -> tuple[Array, Array, Array]:
        X = z[: 6 * self.N].reshape(self.N, 6)
        F = z[6 * self.N :].reshape(self.N - 1, 3)
        return X[:, :3].copy(), X[:, 3:].copy(), F.copy()


def solve_translation(prob: TranslationProblem, cfg: Step1Config, backend: str, facets: int = 32) -> TranslationResult:
    """Solve Problem 1 by SCP. Never raises for an ordinary outcome (see TranslationResult.status)."""
    t_start = time.perf_counter()
    res = TranslationResult(status="error", iterations=0, t=prob.t)
    hull = Hull.of(prob.target)
    n_box = len(prob.target.boxes)
    stages: dict[str, _Stage] = {}

    def stage(name: str) -> _Stage:
        if name not in stages:
            stages[name] = _Stage(prob, {"none": 0, "hull": 1, "pieces": n_box}[name], backend, facets, cfg.weight)
        return stages[name]

    r_ref = None
    prev_cost = None
    for k in range(1, cfg.max_iter + 1):
        name = "none" if k == 1 else ("hull" if k == 2 else "pieces")
        stg = stage(name)
        if name != "none":
            assert r_ref is not None
            d, g = signed_distances(prob.target, hull, name, r_ref, prob.R_r, cfg.interior_separation)
            stg.set_keepout(d, g, r_ref, prob.radius)
        out = stg.sub.solve(stg.values, stg.b, stg.q)
        if not res.record(out, k, f"step 1 iteration {k} ({name} keep-out)"):
            break
        r_c, v_c, f0 = stg.unpack(out.z)
        res.r_c, res.v_c, res.f0 = r_c, v_c, f0
        margin = union_signed_distance(prob.target, r_c, prob.R_r)[1:-1] - prob.radius[1:-1]
        res.min_keepout_margin = float(margin.min()) if margin.size else None
        if k == 1 and (margin.size == 0 or margin.min() >= 0.0):
            res.status = "optimal"
            res.message = "seed clears the keep-out zone: unconstrained optimum"
            break
        if k >= 4 and prev_cost is not None and abs(out.cost - prev_cost) <= cfg.eps_rel * abs(prev_cost):
            res.status = "optimal"
            break
        prev_cost = out.cost if name == "pieces" else None
        r_ref = r_c
    else:
        res.status = "not_converged"
        res.message = f"step 1: no convergence in {cfg.max_iter} iterations"
    res.solve_time = time.perf_counter() - t_start
    return res
