"""Keep-out geometry (Sec. 4.1, eq. 51-53): signed distances from a point to the target's convex pieces.

The target shape S_RSO is a union of oriented boxes (body frame). For the SCP of Problem 1 the
pieces are used in the order that guarantees convergence (Virgili-Llop et al. 2019):
iteration 1 none, iteration 2 the convex hull of all boxes, iteration 3 on every box.

Signed distances are positive outside. For a box the value and the unit gradient are exact. For
the hull the outside value is the largest facet-plane distance (a lower bound of the true distance
with the facet normal as gradient), so its linearisation is still a supporting half-space of the
hull: a point that satisfies it is outside the hull by at least that margin. Since the signed
distance to a convex set is convex, every linearisation (eq. 52) under-estimates it, so each
linearised constraint is conservative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull

from .target import TargetModel

Array = NDArray[np.float64]


def box_signed_distance(p_body: Array, center: Array, half: Array, rot: Array) -> tuple[Array, Array]:
    """Signed distance and unit outward gradient from points to one box, all in the target body frame.

    p_body [k x 3] -> (d [k], n [k x 3]).
    """
    local = (p_body - center) @ rot  # box frame
    excess = np.abs(local) - half
    outside = np.maximum(excess, 0.0)
    d_out = np.linalg.norm(outside, axis=1)
    is_out = d_out > 0
    # outside: gradient along (p - closest point)
    g_out = np.sign(local) * outside / np.where(is_out, d_out, 1.0)[:, None]
    # inside: the nearest face
    j = np.argmax(excess, axis=1)
    d_in = excess[np.arange(len(local)), j]
    g_in = np.zeros_like(local)
    g_in[np.arange(len(local)), j] = np.sign(local[np.arange(len(local)), j]) + (local[np.arange(len(local)), j] == 0)
    d = np.where(is_out, d_out, d_in)
    g = np.where(is_out[:, None], g_out, g_in)
    return d, g @ rot.T


@dataclass(frozen=True)
class Hull:
    """Convex hull of the target boxes: facet unit normals [f x 3] and offsets [f] (n . x <= b inside),
    vertices [v x 3] and their centroid [3] (an interior point), body frame."""

    normals: Array
    offsets: Array
    vertices: Array
    center: Array

    @classmethod
    def of(cls, target: TargetModel) -> Hull:
        pts = np.vstack([b.vertices() for b in target.boxes])
        h = ConvexHull(pts)
        eq = h.equations  # n . x + c <= 0 inside, unit normals
        verts = pts[h.vertices]
        return cls(eq[:, :3].copy(), -eq[:, 3].copy(), verts, verts.mean(axis=0))

    def signed_distance(self, p_body: Array) -> tuple[Array, Array]:
        vals = p_body @ self.normals.T - self.offsets
        j = np.argmax(vals, axis=1)
        return vals[np.arange(len(p_body)), j], self.normals[j]

    def radial_support(self, p_body: Array) -> tuple[Array, Array]:
        """(value [k], unit direction [k x 3]) of the hull's supporting plane along ``u = (p - center) / |p - center|``:
        value ``u . p - max_v u . v`` (<= 0 inside the hull). Its linearisation ``u . x - max_v u . v`` is a
        lower bound of the signed distance everywhere, like every supporting plane."""
        rel = p_body - self.center
        norm = np.linalg.norm(rel, axis=1, keepdims=True)
        u = np.where(norm > 1e-9, rel / np.where(norm > 1e-9, norm, 1.0), np.array([0.0, 0.0, 1.0]))
        support = np.max(u @ self.vertices.T, axis=1)
        return np.sum(u * p_body, axis=1) - support, u


def signed_distances(target: TargetModel, hull: Hull, stage: str, p: Array, R_r: Array, interior: str = "radial") -> tuple[Array, Array]:
    """Signed distances of inertial points p [k x 3] to the pieces of `stage` at target attitudes R_r [k x 3 x 3].

    stage 'hull' -> (d [k x 1], n [k x 1 x 3]); 'pieces' -> (d [k x nbox], n [k x nbox x 3]); gradients inertial.
    ``interior='radial'`` (hull stage): points inside the hull get the supporting plane along the direction from
    the hull's centroid instead of the nearest facet's (see :meth:`Hull.radial_support`).
    """
    p_body = np.einsum("kji,kj->ki", R_r, p)  # R^T p (target CoM at the origin)
    if stage == "hull":
        d, g = hull.signed_distance(p_body)
        if interior == "radial":
            inside = d < 0
            if np.any(inside):
                d_r, g_r = hull.radial_support(p_body[inside])
                d, g = d.copy(), g.copy()
                d[inside], g[inside] = d_r, g_r
        return d[:, None], np.einsum("kij,kj->ki", R_r, g)[:, None, :]
    d, g = _box_distances(target, p_body)
    return d, np.einsum("kij,kbj->kbi", R_r, g)


def _box_distances(target: TargetModel, p_body: Array) -> tuple[Array, Array]:
    """Signed distances [k x nbox] and unit gradients [k x nbox x 3] of body-frame points to every box."""
    out = [box_signed_distance(p_body, b.center, b.half_extents, b.rotation) for b in target.boxes]
    return np.stack([d for d, _ in out], axis=1), np.stack([g for _, g in out], axis=1)


def union_signed_distance(target: TargetModel, p: Array, R_r: Array) -> Array:
    """Exact signed distance of inertial points [k x 3] to the union of boxes (min over boxes), [k]."""
    return _box_distances(target, np.einsum("kji,kj->ki", R_r, p))[0].min(axis=1)
