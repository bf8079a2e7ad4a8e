"""Keep-out geometry (Sec. 4.1, eq. 51-53) against independent computations.

References: dense sampling of the box surface (nearest sample, inside points negative), the exact
Euclidean distance to a convex polytope given by its vertices (scipy's ConvexHull triangulates its
surface; the distance is the smallest closed-form point-to-triangle distance), used both for one box
(its 8 corners) and for the target's hull, and central finite differences. No iterative solver is a
reference, so the tests do not depend on one's incidental behaviour.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from capdet_mc.model.keepout import Hull, box_signed_distance, signed_distances, union_signed_distance
from capdet_mc.model.target import Box, TargetModel


# --------------------------------------------------------------------------- references
def surface_samples(center, half, rot, per_edge=80):
    """Points on the six faces of an oriented box on a uniform grid; returns (points [k x 3], spacing)."""
    pts = []
    spacing = 0.0
    for ax in range(3):
        o = [a for a in range(3) if a != ax]
        g1 = np.linspace(-half[o[0]], half[o[0]], per_edge)
        g2 = np.linspace(-half[o[1]], half[o[1]], per_edge)
        spacing = max(spacing, g1[1] - g1[0], g2[1] - g2[0])
        A, B = np.meshgrid(g1, g2, indexing="ij")
        for side in (-1.0, 1.0):
            loc = np.zeros((A.size, 3))
            loc[:, ax] = side * half[ax]
            loc[:, o[0]] = A.ravel()
            loc[:, o[1]] = B.ravel()
            pts.append(loc)
    loc = np.vstack(pts)
    return center + loc @ rot.T, spacing


def brute_signed_distance(p, center, half, rot, per_edge=80):
    """min distance to surface samples, negative for points inside; and the sampling spacing."""
    surf, h = surface_samples(center, half, rot, per_edge)
    d = np.array([np.sqrt(np.min(np.sum((surf - x) ** 2, axis=1))) for x in p])
    inside = np.all(np.abs((p - center) @ rot) <= half, axis=1)
    return np.where(inside, -d, d), h


def point_triangle_distance(x, tri):
    """Distance from the point x [3] to each triangle tri [T x 3 x 3], in closed form: the foot of the
    perpendicular when it falls inside the triangle, else the nearest point of its three edges."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    h = np.sum((x - a) * n, axis=1)
    foot = x - h[:, None] * n
    inside = np.ones(len(tri), dtype=bool)
    edge = np.full(len(tri), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        inside &= np.sum(np.cross(e, foot - u) * n, axis=1) >= 0  # on the inner side of every edge
        t = np.clip(np.sum((x - u) * e, axis=1) / np.sum(e * e, axis=1), 0.0, 1.0)
        edge = np.minimum(edge, np.linalg.norm(x - u - t[:, None] * e, axis=1))
    return np.where(inside, np.abs(h), edge)


def hull_distance(x, vertices):
    """Euclidean distance from each point of x [k x 3] to the SOLID convex hull of vertices [m x 3]: 0 inside
    (Qhull's facet inequalities), else the minimum over the hull's surface triangles of the exact
    point-to-triangle distance (the nearest hull point of an outside point is on the surface)."""
    ch = ConvexHull(vertices)
    tri = vertices[ch.simplices]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    tri = tri[area > 1e-12 * area.max()]  # Qhull may emit zero-area triangles on coplanar facets; their edges are others'
    x = np.atleast_2d(x)
    inside = np.max(x @ ch.equations[:, :3].T + ch.equations[:, 3], axis=1) <= 0
    return np.array([0.0 if ins else float(np.min(point_triangle_distance(xi, tri))) for xi, ins in zip(x, inside, strict=True)])


def box_corners(center, half, rot):
    s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    return center + (s * half) @ rot.T


def random_box(rng):
    return (rng.uniform(-1, 1, 3), rng.uniform(0.2, 1.2, 3), Rotation.random(random_state=rng).as_matrix())


@pytest.fixture(scope="module")
def boxes_rng():
    return np.random.default_rng(51)


# --------------------------------------------------------------------------- one box
@pytest.mark.parametrize("trial", range(3))
def test_box_signed_distance_against_dense_surface_sampling(trial):
    rng = np.random.default_rng(100 + trial)
    c, h, R = random_box(rng)
    p = c + (rng.uniform(-2.2, 2.2, (200, 3)) * h) @ R.T  # about 1 point in 10 inside
    d, _ = box_signed_distance(p, c, h, R)
    ref, spacing = brute_signed_distance(p, c, h, R)
    inside = ref < 0
    assert 10 < inside.sum() < len(p) - 10  # both kinds of point are exercised
    assert np.all(np.sign(d) == np.sign(ref))
    # sampling can only over-estimate |d|, by at most half a grid cell diagonal
    assert np.all(np.abs(d) <= np.abs(ref) + 1e-12)
    assert np.all(np.abs(ref) - np.abs(d) <= spacing / np.sqrt(2) + 1e-12)


def test_box_signed_distance_outside_equals_the_distance_to_its_surface(boxes_rng):
    """Outside, the value is the Euclidean distance to the solid box: the exact distance to the hull of its corners."""
    c, h, R = random_box(boxes_rng)
    p = c + boxes_rng.uniform(-3, 3, (60, 3)) * np.max(h)
    p = p[np.any(np.abs((p - c) @ R) > h, axis=1)]
    assert len(p) > 40
    d, _ = box_signed_distance(p, c, h, R)
    ref = hull_distance(p, box_corners(c, h, R))
    assert np.all(ref > 0)
    np.testing.assert_allclose(d, ref, atol=1e-12)


def test_box_signed_distance_analytic_regions():
    """Axis-aligned unit-ish box: face, edge and corner regions and the centre, by hand."""
    c, h, R = np.array([1.0, -2.0, 0.5]), np.array([0.5, 1.0, 2.0]), np.eye(3)
    p = c + np.array([[1.5, 0, 0], [0, -1.3, 0.2], [0.8, 1.4, 0], [0.9, -1.2, -2.3], [0, 0, 0], [0.1, 0.2, -1.7]])
    d, g = box_signed_distance(p, c, h, R)
    expect = [1.0, 0.3, np.hypot(0.3, 0.4), np.linalg.norm([0.4, 0.2, 0.3]), -0.5, -0.3]
    np.testing.assert_allclose(d, expect, atol=1e-14)
    np.testing.assert_allclose(g[0], [1, 0, 0], atol=1e-14)
    np.testing.assert_allclose(g[2], [0.6, 0.8, 0], atol=1e-14)
    np.testing.assert_allclose(g[3], np.array([0.4, -0.2, -0.3]) / np.linalg.norm([0.4, 0.2, 0.3]), atol=1e-14)
    np.testing.assert_allclose(g[5], [0, 0, -1], atol=1e-14)


def test_box_gradient_against_finite_differences(boxes_rng):
    c, h, R = random_box(boxes_rng)
    p = c + (boxes_rng.uniform(-2.0, 2.0, (400, 3)) * h) @ R.T
    local = (p - c) @ R
    excess = np.sort(np.abs(local) - h, axis=1)
    inside = excess[:, -1] < 0
    # skip the non-differentiable sets: inside points nearly equidistant from two faces, or near the surface
    keep = (~inside | (excess[:, -1] - excess[:, -2] > 1e-3)) & (np.abs(excess[:, -1]) > 1e-3)
    p = p[keep]
    d, g = box_signed_distance(p, c, h, R)
    eps = 1e-6
    fd = np.stack(
        [(box_signed_distance(p + eps * e, c, h, R)[0] - box_signed_distance(p - eps * e, c, h, R)[0]) / (2 * eps) for e in np.eye(3)],
        axis=1,
    )
    np.testing.assert_allclose(g, fd, atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-12)
    assert inside[keep].sum() > 20 and (~inside[keep]).sum() > 20


# --------------------------------------------------------------------------- convex hull
@pytest.fixture(scope="module")
def hull_case(target):
    pts = np.vstack([b.vertices() for b in target.boxes])
    ch = ConvexHull(pts)
    A, b = ch.equations[:, :3], -ch.equations[:, 3]
    return Hull.of(target), pts, ch, A, b


def test_hull_distance_is_a_lower_bound_of_the_true_distance(hull_case):
    hull, pts, _, A, b = hull_case
    rng = np.random.default_rng(7)
    p = rng.uniform(-5, 5, (80, 3))
    d, n = hull.signed_distance(p)
    out = np.max(p @ A.T - b, axis=1) > 1e-9
    assert out.sum() > 40
    true = hull_distance(p[out], pts)
    assert np.all(d[out] <= true + 1e-12)
    assert np.all(d[out] > 0)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    # inside: minus the distance to the nearest facet plane, which for a convex polytope is the exact depth
    inside = ~out
    np.testing.assert_allclose(d[inside], np.max(p[inside] @ A.T - b, axis=1), atol=1e-12)
    assert np.all(d[inside] <= 1e-9)


def test_hull_distance_is_exact_above_a_facet(hull_case):
    """For x = (a point inside a facet) + s n, the facet point is the nearest hull point: d = s exactly."""
    hull, pts, ch, A, b = hull_case
    rng = np.random.default_rng(8)
    checked = 0
    for f in rng.choice(len(ch.simplices), size=40):
        tri = pts[ch.simplices[f]]
        w = rng.dirichlet(np.ones(3)) * 0.9 + 0.1 / 3  # strictly inside the triangle
        s = rng.uniform(0.05, 3.0)
        x = w @ tri + s * A[f]
        d, n = hull.signed_distance(x[None, :])
        assert d[0] == pytest.approx(s, abs=1e-9)
        assert hull_distance(x, pts)[0] == pytest.approx(s, abs=1e-12)
        assert abs(n[0] @ A[f]) == pytest.approx(1.0, abs=1e-9)
        checked += 1
    assert checked == 40


def test_hull_contains_every_box(hull_case, target):
    hull, pts, _, _, _ = hull_case
    d, _ = hull.signed_distance(pts)
    assert np.all(d <= 1e-12)
    rng = np.random.default_rng(9)
    for bx in target.boxes:
        inner = bx.center + (rng.uniform(-1, 1, (200, 3)) * bx.half_extents) @ bx.rotation.T
        assert np.all(hull.signed_distance(inner)[0] <= 1e-12)


# --------------------------------------------------------------------------- union of boxes
def test_union_distance_is_the_minimum_over_boxes_at_any_attitude(target):
    rng = np.random.default_rng(10)
    k = 200
    p = rng.uniform(-6, 6, (k, 3))
    R_r = Rotation.random(k, random_state=rng).as_matrix()
    u = union_signed_distance(target, p, R_r)
    d, g = signed_distances(target, Hull.of(target), "pieces", p, R_r)
    per_box = []
    for i, bx in enumerate(target.boxes):
        # each box rotated into the inertial frame by the target attitude, computed point by point
        di = np.array(
            [box_signed_distance(p[j : j + 1], R_r[j] @ bx.center, bx.half_extents, R_r[j] @ bx.rotation)[0][0] for j in range(k)]
        )
        gi = np.array(
            [box_signed_distance(p[j : j + 1], R_r[j] @ bx.center, bx.half_extents, R_r[j] @ bx.rotation)[1][0] for j in range(k)]
        )
        np.testing.assert_allclose(d[:, i], di, atol=1e-12)
        np.testing.assert_allclose(g[:, i], gi, atol=1e-12)
        per_box.append(di)
    np.testing.assert_allclose(u, np.min(per_box, axis=0), atol=1e-12)


def test_union_distance_outside_is_the_euclidean_distance_to_the_shape(target):
    """Outside every box the union's value is the true distance to the union (the smallest exact distance to a box)."""
    rng = np.random.default_rng(11)
    p = rng.uniform(-5, 5, (40, 3))
    R_r = Rotation.random(len(p), random_state=rng).as_matrix()
    u = union_signed_distance(target, p, R_r)
    for x, R, val in zip(p, R_r, u, strict=True):
        ref = min(hull_distance(x, box_corners(R @ bx.center, bx.half_extents, R @ bx.rotation))[0] for bx in target.boxes)
        if ref > 0:
            assert val == pytest.approx(ref, abs=1e-12)
        else:
            assert val <= 1e-9  # inside some box: negative


def test_union_of_overlapping_custom_boxes():
    """A T-shaped union: points in the overlap are inside both boxes; min over boxes keeps the sign right."""
    boxes = (Box(np.zeros(3), np.array([1.0, 0.2, 0.2]), np.eye(3)), Box(np.array([0.0, 0.0, 0.5]), np.array([0.2, 0.2, 0.7]), np.eye(3)))
    tm = TargetModel(1.0, np.eye(3), np.zeros(3), np.array([0.0, 0.0, 1.0]), boxes)
    p = np.array([[0.0, 0.0, 0.1], [0.9, 0.0, 0.0], [0.0, 0.0, 1.1], [0.6, 0.0, 0.8], [3.0, 0.0, 0.0]])
    R = np.broadcast_to(np.eye(3), (len(p), 3, 3))
    u = union_signed_distance(tm, p, R)
    np.testing.assert_allclose(u[:3], [-0.2, -0.1, -0.1], atol=1e-12)  # the deeper of the two boxes
    assert u[3] == pytest.approx(0.4, abs=1e-12)  # nearer to the stem's side face than to the bar's top
    assert u[4] == pytest.approx(2.0, abs=1e-12)


# --------------------------------------------------------------------------- eq. 52 is conservative
def test_linearised_keepout_never_overestimates_the_distance(target):
    """The signed distance to a convex set is convex, so d(p) + n(p).(x - p) <= d(x) for every x (eq. 52);
    for the hull the linearisation is one facet plane, below the true distance everywhere."""
    rng = np.random.default_rng(12)
    hull = Hull.of(target)
    pts = np.vstack([b.vertices() for b in target.boxes])
    ch = ConvexHull(pts)
    A, b = ch.equations[:, :3], -ch.equations[:, 3]
    P = rng.uniform(-5, 5, (300, 3))
    X = rng.uniform(-5, 5, (300, 3))
    for bx in target.boxes:
        dp, gp = box_signed_distance(P, bx.center, bx.half_extents, bx.rotation)
        dx, _ = box_signed_distance(X, bx.center, bx.half_extents, bx.rotation)
        assert np.all(dp + np.sum(gp * (X - P), axis=1) <= dx + 1e-12)
    dp, n = hull.signed_distance(P)
    lin = dp + np.sum(n * (X - P), axis=1)
    dx, _ = hull.signed_distance(X)
    assert np.all(lin <= dx + 1e-12)
    far = np.max(X @ A.T - b, axis=1) > 1e-6
    true = hull_distance(X[far], pts)
    assert np.all(lin[far] <= true + 1e-12)
    # the hull gradient is the facet normal: finite differences of the (piecewise-linear) value
    eps = 1e-7
    fd = np.stack([(hull.signed_distance(P + eps * e)[0] - hull.signed_distance(P - eps * e)[0]) / (2 * eps) for e in np.eye(3)], axis=1)
    vals = np.sort(P @ A.T - b, axis=1)
    clear = vals[:, -1] - vals[:, -2] > 1e-5  # away from ties between facets
    np.testing.assert_allclose(fd[clear], n[clear], atol=1e-6)


def test_signed_distances_rotate_with_the_target(target):
    """Inertial points against the rotating target: the body-frame value, the gradient rotated back."""
    rng = np.random.default_rng(13)
    hull = Hull.of(target)
    p = rng.uniform(-5, 5, (50, 3))
    R_r = Rotation.random(len(p), random_state=rng).as_matrix()
    d, n = signed_distances(target, hull, "hull", p, R_r, interior="nearest")
    for j in range(len(p)):
        dj, nj = hull.signed_distance((R_r[j].T @ p[j])[None, :])
        assert d[j, 0] == pytest.approx(dj[0], abs=1e-12)
        np.testing.assert_allclose(n[j, 0], R_r[j] @ nj[0], atol=1e-12)


# --------------------------------------------------------------------------- interior seed points (hull iteration)
def test_radial_support_plane_is_a_supporting_plane_below_the_true_distance(hull_case):
    """For a seed point inside the hull the radial plane u . x = max_v u . v touches the hull (some vertex on it,
    none beyond) and its linearisation never exceeds the signed distance of any point: a sphere whose centre
    satisfies u . x - max_v u . v >= R cannot meet the hull."""
    hull, pts, _, A, b = hull_case
    rng = np.random.default_rng(21)
    P = rng.uniform(-1.0, 1.0, (60, 3)) * np.array([0.6, 3.5, 0.9])  # mostly inside the body and panels
    d_in, _ = hull.signed_distance(P)
    P = P[d_in < -1e-3]
    assert len(P) > 30
    val, u = hull.radial_support(P)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-12)
    assert np.all(val <= 1e-12)  # inside: on the inner side of its own supporting plane
    offsets = np.sum(u * P, axis=1) - val  # plane offsets max_v u . v
    np.testing.assert_allclose(np.max(pts @ u.T, axis=0), offsets, atol=1e-12)  # touches the hull, no vertex beyond
    X = rng.uniform(-6, 6, (40, 3))
    far = np.max(X @ A.T - b, axis=1) > 1e-6
    true = hull_distance(X[far], pts)
    for i in range(len(P)):
        lin = val[i] + (X - P[i]) @ u[i]
        assert np.all(lin[far] <= true + 1e-12)
        d_x, _ = hull.signed_distance(X[~far])
        assert np.all(lin[~far] <= d_x + 1e-12)  # inside: below minus the depth as well


def test_interior_option_changes_only_points_inside_the_hull(target):
    rng = np.random.default_rng(22)
    hull = Hull.of(target)
    R_r = Rotation.random(200, random_state=rng).as_matrix()
    p = np.einsum("kij,kj->ki", R_r, rng.uniform(-1, 1, (200, 3)) * np.array([1.5, 4.5, 1.5]))  # around the target
    d0, n0 = signed_distances(target, hull, "hull", p, R_r, interior="nearest")
    d1, n1 = signed_distances(target, hull, "hull", p, R_r, interior="radial")
    out = d0[:, 0] >= 0
    assert out.sum() > 50 and (~out).sum() > 20
    np.testing.assert_array_equal(d1[out], d0[out])
    np.testing.assert_array_equal(n1[out], n0[out])
    p_body = np.einsum("kji,kj->ki", R_r, p)
    val, u = hull.radial_support(p_body[~out])
    np.testing.assert_allclose(d1[~out, 0], val, atol=1e-12)
    np.testing.assert_allclose(n1[~out, 0], np.einsum("kij,kj->ki", R_r[~out], u), atol=1e-12)
