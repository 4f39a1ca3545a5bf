"""opifex.geometry.mesh: grids, adaptive trees, DistMesh triangulation and quality metrics."""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from opifex.geometry import Circle, Rectangle, Sphere
from opifex.geometry.mesh import (
    TriangleMesh,
    adaptive_refinement,
    find_corners,
    geometry_grid,
    structured_grid,
    summarize_quality,
    triangle_quality,
    triangulate,
)

ORIGIN = jnp.array([0.0, 0.0])


def square_minus_disk():
    return Rectangle(center=ORIGIN, width=2.0, height=2.0) - Circle(center=ORIGIN, radius=0.5)


def slotted_annulus():
    outer = Circle(center=ORIGIN, radius=1.0)
    inner = Circle(center=ORIGIN, radius=0.5)
    slot = Rectangle(center=ORIGIN, width=0.2, height=1.5)
    return (outer - inner) - slot


def slotted_annulus_area() -> float:
    # each slot piece is {|x| < 0.1, sqrt(0.25 - x^2) < y < 0.75}; the integral of
    # sqrt(r^2 - x^2) over [-a, a] is a sqrt(r^2 - a^2) + r^2 asin(a / r)
    a, r = 0.1, 0.5
    under_arc = a * math.sqrt(r * r - a * a) + r * r * math.asin(a / r)
    piece = 2 * a * 0.75 - under_arc
    return math.pi * (1.0 - 0.25) - 2 * piece


# ----------------------------------------------------------------------------- grids
@pytest.mark.parametrize("res", [(5, 7), (3, 4, 6)])
def test_structured_grid_matches_numpy_meshgrid(res):
    bounds = np.array([[-1.0, 2.0], [0.5, 1.5], [-3.0, -1.0]])[: len(res)]
    points, grids = structured_grid(bounds, res)
    axes = [np.linspace(lo, hi, r) for (lo, hi), r in zip(bounds, res, strict=True)]
    truth = np.meshgrid(*axes, indexing="ij")
    for g, t in zip(grids, truth, strict=True):
        np.testing.assert_allclose(g, t, rtol=1e-14)
    np.testing.assert_allclose(points, np.stack([t.ravel() for t in truth], -1), rtol=1e-14)


def test_structured_grid_int_resolution_and_float32():
    points, (x, _) = structured_grid(jnp.array([[0.0, 1.0], [0.0, 2.0]], jnp.float32), 3)
    assert points.dtype == jnp.float32 and x.shape == (3, 3)
    np.testing.assert_allclose(points[4], [0.5, 1.0])


@pytest.mark.parametrize(
    "bounds, res, match",
    [
        (np.zeros((2, 3)), 4, "bounds must have shape"),
        (np.array([[0.0, 1.0], [1.0, 1.0]]), 4, "min < max"),
        (np.array([[0.0, 1.0], [0.0, 1.0]]), 1, "resolution"),
        (np.array([[0.0, 1.0], [0.0, 1.0]]), (3, 3, 3), "resolution"),
        (np.array([[0.0, 1.0], [0.0, 1.0]]), (3, 2.5), "resolution"),
    ],
)
def test_structured_grid_rejects_bad_input(bounds, res, match):
    with pytest.raises(ValueError, match=match):
        structured_grid(bounds, res)


def test_geometry_grid_flags_against_exact_disk_geometry():
    r = 0.7
    disk = Circle(center=jnp.array([0.1, -0.2]), radius=r)
    grid = geometry_grid(disk, 41, bounds=np.array([[-1.0, 1.0], [-1.0, 1.0]]))
    full, _ = structured_grid(np.array([[-1.0, 1.0], [-1.0, 1.0]]), 41)
    full = np.asarray(full)
    c = np.array([0.1, -0.2])
    inside = np.linalg.norm(full - c, axis=1) <= r
    np.testing.assert_array_equal(np.asarray(grid.index), np.flatnonzero(inside))
    np.testing.assert_allclose(grid.points, full[inside])
    dx = 2.0 / 40
    np.testing.assert_allclose(grid.spacing, [dx, dx])
    # exact cut test: the circle meets the box [p - dx/2, p + dx/2] iff r lies between the
    # nearest and the farthest distance from the centre to the box
    lo, hi = full[inside] - dx / 2, full[inside] + dx / 2
    nearest = np.linalg.norm(np.clip(c, lo, hi) - c, axis=1)
    farthest = np.linalg.norm(np.maximum(np.abs(lo - c), np.abs(hi - c)), axis=1)
    truly_cut = (nearest <= r) & (r <= farthest)
    cut, near = np.asarray(grid.cut), np.asarray(grid.near_boundary)
    assert not np.any(cut & ~truly_cut)  # no false cut flags
    assert np.all(near[truly_cut])  # near_boundary never misses a cut cell
    # the corner test only misses cells the arc clips without containing a corner
    assert cut.sum() >= 0.9 * truly_cut.sum() and truly_cut.sum() > 20


def test_geometry_grid_rejects_bad_input():
    with pytest.raises(ValueError, match="geometry must be"):
        geometry_grid(np.zeros(2), 4)
    with pytest.raises(ValueError, match=r"bounds must have shape \(2, 2\)"):
        geometry_grid(Circle(center=ORIGIN, radius=1.0), 4, bounds=np.tile([0.0, 1.0], (3, 1)))


# ----------------------------------------------------------------------------- trees
def _boxes(tree):
    c, s = np.asarray(tree.centers), np.asarray(tree.sizes)
    return c - s / 2, c + s / 2


def _touching_pairs(lo, hi, tol=1e-12):
    """Brute force: pairs of boxes that share at least a corner, and pairs that overlap."""
    olo = np.maximum(lo[:, None, :], lo[None, :, :])
    ohi = np.minimum(hi[:, None, :], hi[None, :, :])
    touch = np.all(ohi >= olo - tol, axis=-1)
    overlap = np.all(ohi > olo + tol, axis=-1)
    np.fill_diagonal(touch, False)
    np.fill_diagonal(overlap, False)
    return touch, overlap


def test_quadtree_tiles_box_refines_boundary_and_is_balanced():
    disk = Circle(center=jnp.array([0.13, -0.07]), radius=0.61)
    bounds = np.array([[-1.0, 1.0], [-1.0, 1.0]])
    max_level = 6
    tree = adaptive_refinement(disk, max_level, bounds=bounds)
    lo, hi = _boxes(tree)
    lv = np.asarray(tree.levels)
    np.testing.assert_allclose(np.prod(hi - lo, axis=1).sum(), 4.0, rtol=1e-12)
    touch, overlap = _touching_pairs(lo, hi)
    assert not overlap.any()
    i, j = np.nonzero(touch)
    assert np.all(np.abs(lv[i] - lv[j]) <= 1)  # 2:1 balance over faces and corners
    # exact crossing: the circle meets a box iff r is between its nearest and farthest point
    c = np.array([0.13, -0.07])
    nearest = np.linalg.norm(np.clip(c, lo, hi) - c, axis=1)
    farthest = np.linalg.norm(np.maximum(np.abs(lo - c), np.abs(hi - c)), axis=1)
    crossed = (nearest <= 0.61) & (0.61 <= farthest)
    assert crossed.sum() > 50 and np.all(lv[crossed] == max_level)
    assert np.all(np.asarray(tree.crossed)[crossed])
    # without balancing the tree is coarser and the flagged leaves are the same set
    raw = adaptive_refinement(disk, max_level, bounds=bounds, balance=False)
    assert raw.n_leaves < tree.n_leaves
    assert int(raw.crossed.sum()) == int(tree.crossed.sum())
    rlo, rhi = _boxes(raw)
    np.testing.assert_allclose(np.prod(rhi - rlo, axis=1).sum(), 4.0, rtol=1e-12)
    ti, tj = np.nonzero(_touching_pairs(rlo, rhi)[0])
    assert np.any(np.abs(np.asarray(raw.levels)[ti] - np.asarray(raw.levels)[tj]) > 1)


def test_octree_and_user_criterion():
    ball = Sphere(center=jnp.array([0.0, 0.0, 0.0]), radius=0.5)
    tree = adaptive_refinement(ball, 3, bounds=np.array([[-1.0, 1.0]] * 3))
    lo, hi = _boxes(tree)
    np.testing.assert_allclose(np.prod(hi - lo, axis=1).sum(), 8.0, rtol=1e-12)
    touch, overlap = _touching_pairs(lo, hi)
    assert not overlap.any()
    i, j = np.nonzero(touch)
    assert np.all(np.abs(np.asarray(tree.levels)[i] - np.asarray(tree.levels)[j]) <= 1)
    # a user criterion: refine every cell reaching left of x = -0.5 (far from the disk)
    disk = Circle(center=jnp.array([0.5, 0.5]), radius=0.1)
    tree = adaptive_refinement(
        disk,
        4,
        criterion=lambda c, s: c[:, 0] - s[:, 0] / 2 < -0.5,
        bounds=np.array([[-1.0, 1.0]] * 2),
    )
    c, lv = np.asarray(tree.centers), np.asarray(tree.levels)
    assert np.all(lv[c[:, 0] < -0.5] == 4)
    assert np.any(lv[c[:, 0] > 0] <= 2)


def test_adaptive_refinement_rejects_bad_input():
    disk = Circle(center=ORIGIN, radius=0.5)
    with pytest.raises(ValueError, match="max_level must be"):
        adaptive_refinement(disk, -1)
    with pytest.raises(ValueError, match="min_level must be <= max_level"):
        adaptive_refinement(disk, 2, min_level=3)
    with pytest.raises(ValueError, match="criterion must return shape"):
        adaptive_refinement(disk, 2, criterion=lambda c, s: jnp.array([True]))


# ----------------------------------------------------------------------------- quality
def _quality_numpy(tri):
    """Independent truth: angles by the law of cosines, r = A / s, R = abc / (4 A)."""
    a = np.linalg.norm(tri[..., 2, :] - tri[..., 1, :], axis=-1)
    b = np.linalg.norm(tri[..., 0, :] - tri[..., 2, :], axis=-1)
    c = np.linalg.norm(tri[..., 1, :] - tri[..., 0, :], axis=-1)
    ang_a = np.arccos(np.clip((b * b + c * c - a * a) / (2 * b * c), -1, 1))
    ang_b = np.arccos(np.clip((a * a + c * c - b * b) / (2 * a * c), -1, 1))
    ang = np.stack([ang_a, ang_b, np.pi - ang_a - ang_b], -1)
    u, v = tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :]
    area = 0.5 * (u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])
    s = (a + b + c) / 2
    ratio = 2 * (np.abs(area) / s) / (a * b * c / (4 * np.abs(area)))
    edges = np.stack([a, b, c], -1)
    return np.rad2deg(ang.min(-1)), ratio, edges.max(-1) / edges.min(-1), area


def test_triangle_quality_closed_forms_and_numpy_truth():
    eq = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, math.sqrt(3) / 2]])
    q = triangle_quality(eq)
    np.testing.assert_allclose([q.min_angle, q.radius_ratio, q.edge_ratio], [60, 1, 1], rtol=1e-12)
    right = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    q = triangle_quality(right)
    # right isosceles: r = (2 - sqrt 2) / 2, R = sqrt(2) / 2
    np.testing.assert_allclose(q.radius_ratio, 2 * (2 - math.sqrt(2)) / 2 / (math.sqrt(2) / 2))
    np.testing.assert_allclose([q.min_angle, q.edge_ratio, q.area], [45, math.sqrt(2), 0.5])
    tris = np.random.default_rng(0).normal(size=(200, 3, 2))
    q = triangle_quality(tris)
    for got, want in zip(q, _quality_numpy(tris), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    # indexed form, jit and vmap give the same numbers
    pts, idx = tris.reshape(-1, 2), np.arange(600).reshape(200, 3)
    np.testing.assert_allclose(triangle_quality(pts, idx).radius_ratio, q.radius_ratio)
    jitted = jax.jit(triangle_quality)(jnp.asarray(tris))
    vmapped = jax.vmap(triangle_quality)(jnp.asarray(tris))
    np.testing.assert_allclose(jitted.min_angle, q.min_angle, rtol=1e-12)
    np.testing.assert_allclose(vmapped.radius_ratio, q.radius_ratio, rtol=1e-12)
    summary = summarize_quality(q)
    assert summary["n_triangles"] == 200
    np.testing.assert_allclose(summary["min_angle_min"], np.min(q.min_angle))


def test_triangle_quality_gradients():
    tri = jnp.array([[0.0, 0.0], [1.0, 0.1], [0.3, 0.8]])
    f = lambda t: triangle_quality(t).radius_ratio  # noqa: E731
    # both modes in one compilation (eager transforms compile every piece on its own)
    jac, jac_rev = jax.jit(lambda t: (jax.jacfwd(f)(t), jax.jacrev(f)(t)))(tri)
    np.testing.assert_allclose(jac, jac_rev, rtol=1e-10)
    eps = 1e-6
    fd = np.zeros((3, 2))
    for i, j in itertools.product(range(3), range(2)):
        e = np.zeros((3, 2))
        e[i, j] = eps
        fd[i, j] = (f(tri + e) - f(tri - e)) / (2 * eps)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-8)
    # degenerate triangles (collinear, and all three vertices equal): finite gradients
    grad = jax.jit(jax.grad(lambda t: sum(jnp.sum(x) for x in triangle_quality(t)[:2])))
    for bad in (jnp.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), jnp.zeros((3, 2))):
        assert np.all(np.isfinite(grad(bad)))


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-3, 3), min_size=6, max_size=6),
    st.floats(0, 2 * math.pi),
    st.floats(0.1, 10.0),
)
def test_quality_is_similarity_invariant(coords, theta, scale):
    tri = np.asarray(coords).reshape(3, 2)
    q = triangle_quality(tri)
    if not float(abs(q.area)) > 1e-3:
        return
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    q2 = triangle_quality(scale * tri @ rot.T + np.array([1.5, -2.0]))
    np.testing.assert_allclose(q2.min_angle, q.min_angle, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(q2.radius_ratio, q.radius_ratio, rtol=1e-7, atol=1e-9)
    assert 0 < float(q.radius_ratio) <= 1 + 1e-12 and float(q.min_angle) <= 60 + 1e-9


def test_triangle_quality_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"vertices must have shape \(\.\.\., 3, 2\)"):
        triangle_quality(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="triangles must be integer"):
        triangle_quality(np.zeros((4, 2)), np.zeros((2, 3)))


# ----------------------------------------------------------------------------- meshes
def _check_valid_triangulation(mesh: TriangleMesh, holes: int):
    tri = np.asarray(mesh.triangles)
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert set(np.unique(counts)) <= {1, 2}  # every edge in one (boundary) or two triangles
    assert mesh.boundary_edges.shape[0] == int(np.sum(counts == 1))
    assert mesh.n_points - len(counts) + mesh.n_triangles == 1 - holes
    assert mesh.euler_characteristic() == 1 - holes
    assert np.all(np.asarray(mesh.triangle_areas()) > 0)  # counter-clockwise, none flat
    assert set(np.unique(tri)) == set(range(mesh.n_points))  # no unused nodes
    flags = np.zeros(mesh.n_points, bool)
    flags[np.asarray(mesh.boundary_edges).ravel()] = True
    np.testing.assert_array_equal(flags, np.asarray(mesh.boundary_nodes))


@pytest.fixture(scope="module")
def square_mesh():
    return triangulate(square_minus_disk(), 0.1, return_stats=True)


def test_square_minus_disk_mesh_meets_targets(square_mesh):
    mesh, stats = square_mesh
    h, geom = 0.1, square_minus_disk()
    assert stats.converged
    q = mesh.quality_summary()
    assert q["min_angle_min"] > 30.0 and q["radius_ratio_min"] > 0.6
    assert q["radius_ratio_mean"] > 0.9
    np.testing.assert_allclose(float(mesh.area()), 4 - math.pi / 4, rtol=1e-2)
    _check_valid_triangulation(mesh, holes=1)
    p, b = np.asarray(mesh.points), np.asarray(mesh.boundary_nodes)
    assert np.max(np.abs(np.asarray(geom.distance(p[b])))) < 1e-3 * h
    centroids = np.asarray(mesh.centroids())
    assert np.all(np.asarray(geom.distance(centroids)) < 0)
    assert not np.any(np.linalg.norm(centroids, axis=1) < 0.5)  # the hole stays a hole
    # boundary nodes on the hole and on the square; the four corners are nodes
    r = np.linalg.norm(p[b], axis=1)
    assert np.sum(np.abs(r - 0.5) < 1e-6) >= 25 and np.sum(np.abs(r - 0.5) > 0.4) >= 60
    for corner in itertools.product((-1.0, 1.0), repeat=2):
        assert np.min(np.linalg.norm(p - np.array(corner), axis=1)) < 1e-9
    # edge lengths near the target
    e = np.asarray(mesh.edges())
    lengths = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    assert 0.08 < np.median(lengths) < 0.13


def test_slotted_annulus_mesh():
    geom = slotted_annulus()
    mesh = triangulate(geom, 0.1)
    q = mesh.quality_summary()
    assert q["min_angle_min"] > 30.0 and q["radius_ratio_min"] > 0.6
    np.testing.assert_allclose(float(mesh.area()), slotted_annulus_area(), rtol=1e-2)
    _check_valid_triangulation(mesh, holes=1)
    centroids = np.asarray(mesh.centroids())
    assert np.all(np.asarray(geom.distance(centroids)) < 0)
    # no triangle inside the slot, and the eight slot corners are nodes
    in_slot = (np.abs(centroids[:, 0]) < 0.1) & (np.abs(centroids[:, 1]) < 0.75)
    assert not in_slot.any()
    y_arc = math.sqrt(0.25 - 0.01)
    p = np.asarray(mesh.points)
    for sx, sy, y in itertools.product((-1, 1), (-1, 1), (0.75, y_arc)):
        assert np.min(np.linalg.norm(p - np.array([0.1 * sx, y * sy]), axis=1)) < 1e-6
    # boundary edges within 0.8-1.15 h on both loops (up to 1.22 h before the boundary was
    # seeded, 1.82 h at h = 0.11); on the circles the chords sag less than a 1.3 h one
    ends = p[np.asarray(mesh.boundary_edges)]
    length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
    assert length.max() <= 0.115 and length.min() >= 0.08
    radius = np.linalg.norm(ends, axis=-1)
    for r in (0.5, 1.0):
        arc = np.all(np.abs(radius - r) < 1e-9, axis=1)
        sag = np.abs(np.asarray(geom.distance(ends[arc].mean(axis=1))))
        assert arc.sum() > 20 and sag.max() <= _chord_sag(0.13, r)


def test_plate_with_two_holes_converges_at_h_0_1():
    # the example's plate (4 x 2 minus two discs r = 0.5 at (+-1, 0)), corners given: plain
    # forward-Euler DistMesh stopped unconverged after 500 steps here (h = 0.1, 0.11, 0.09)
    r, centres = 0.5, np.array([[-1.0, 0.0], [1.0, 0.0]])
    holes = [Circle(center=jnp.asarray(c), radius=r) for c in centres]
    geom = Rectangle(center=ORIGIN, width=4.0, height=2.0) - holes[0] - holes[1]
    corners = np.array([[-2.0, -1.0], [2.0, -1.0], [2.0, 1.0], [-2.0, 1.0]])
    mesh, stats = triangulate(
        geom, 0.1, fixed_points=corners, detect_corners=False, return_stats=True
    )
    assert stats.converged and stats.steps < 400
    q = mesh.quality_summary()
    assert q["min_angle_min"] > 30.0 and q["radius_ratio_min"] > 0.6
    _check_valid_triangulation(mesh, holes=2)
    # area = exact area + the circular segments the hole chords cut off, r^2 (t - sin t) / 2
    # with t = 2 asin(l / 2r) (Bronshtein & Semendyayev, sec. 3.1.5)
    p = np.asarray(mesh.points)
    ends = p[np.asarray(mesh.boundary_edges)]
    gap = np.linalg.norm(ends[:, :, None, :] - centres[None, None], axis=-1) - r
    on_hole = np.any(np.all(np.abs(gap) < 1e-9, axis=1), axis=1)
    t = 2.0 * np.arcsin(np.linalg.norm(ends[on_hole, 1] - ends[on_hole, 0], axis=1) / (2 * r))
    segments = np.sum(0.5 * r * r * (t - np.sin(t)))
    assert on_hole.sum() > 50
    np.testing.assert_allclose(float(mesh.area()), 8.0 - 2 * math.pi * r * r + segments, atol=1e-12)


def _boundary_components(mesh: TriangleMesh) -> list[np.ndarray]:
    """The boundary edges `(k, 2)` of each connected boundary loop (scipy's components of
    the boundary-edge graph: an independent route to the loops the mesher seeds)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    be = np.asarray(mesh.boundary_edges)
    n = mesh.n_points
    graph = coo_matrix((np.ones(len(be)), (be[:, 0], be[:, 1])), shape=(n, n))
    labels = connected_components(graph, directed=False)[1][be[:, 0]]
    return [be[labels == k] for k in np.unique(labels)]


def _chord_sag(length, radius):
    """Largest distance between a chord of `length` and its arc on a circle of `radius`."""
    return radius - np.sqrt(radius**2 - (length / 2) ** 2)


PLATE_CORNERS = np.array([[-2.0, -1.0], [2.0, -1.0], [2.0, 1.0], [-2.0, 1.0]])


def plate_with_holes(radii=(0.5, 0.5)):
    """The example's plate, 4 x 2 minus discs centred at (-1, 0) and (1, 0)."""
    plate = Rectangle(center=ORIGIN, width=4.0, height=2.0)
    for x, r in zip((-1.0, 1.0), radii, strict=True):
        plate = plate - Circle(center=jnp.array([x, 0.0]), radius=r)
    return plate


@pytest.fixture(scope="module")
def coarse_plate_mesh():
    # h = 0.17 on holes of r = 0.5 (about 3 h): plain DistMesh put 17 nodes on each hole
    # here, with boundary edges up to 1.66 h and chords sagging 2.0e-2 (2.8x h^2 / (8 r))
    mesh, stats = triangulate(
        plate_with_holes(),
        0.17,
        fixed_points=PLATE_CORNERS,
        detect_corners=False,
        return_stats=True,
    )
    return mesh, stats


def test_boundary_edges_conform_next_to_small_holes(coarse_plate_mesh):
    # seeded by arc length, each hole starts with ceil(2 pi r / h) = 19 edges of 0.97 h (a
    # closed curve rounds up, like gmsh) and the rectangle's sides with 4 / h and 2 / h
    # rounded (24 and 12); the nodes slide but keep every boundary edge within 0.8-1.3 h
    mesh, stats = coarse_plate_mesh
    h, r, geom = 0.17, 0.5, plate_with_holes()
    centres = np.array([[-1.0, 0.0], [1.0, 0.0]])
    assert stats.converged
    _check_valid_triangulation(mesh, holes=2)
    q = mesh.quality_summary()
    assert q["min_angle_min"] > 35.0 and q["radius_ratio_min"] > 0.7
    p = np.asarray(mesh.points)
    loops = _boundary_components(mesh)
    assert len(loops) == 3
    holes_seen = set()
    for edges in loops:
        a, b = p[edges[:, 0]], p[edges[:, 1]]
        length = np.linalg.norm(b - a, axis=1)
        assert length.max() <= 1.3 * h and length.min() >= 0.8 * h
        mid = 0.5 * (a + b)
        gap = np.abs(np.linalg.norm(a[:, None, :] - centres[None], axis=-1) - r)
        hole = np.flatnonzero((gap < 1e-9).all(axis=0))
        if hole.size == 0:  # the rectangle: chords on straight sides
            assert np.max(np.abs(np.asarray(geom.distance(mid)))) < 1e-12
            assert len(edges) == 2 * (24 + 12)  # the seeded count: no node pushed in
            continue
        holes_seen.add(int(hole[0]))
        # both ends on the circle (projected), so the midpoint's SDF is the chord's sag:
        # within the exact sag of a 1.3 h chord, h^2 / (8 r) to leading order
        sdf = np.abs(np.asarray(geom.distance(mid)))
        np.testing.assert_allclose(sdf, _chord_sag(length, r), rtol=1e-9, atol=1e-15)
        assert sdf.max() <= _chord_sag(1.3 * h, r)
        assert len(edges) == math.ceil(2 * math.pi * r / h)  # closed loop, integer count
    assert holes_seen == {0, 1}


def test_relaxation_compiles_once_per_structure(coarse_plate_mesh):
    # nodes are padded to a power of two, so a plate of the same structure (other radii)
    # at another h runs the same compiled relaxation: 309 and 380 nodes both run as 512
    from opifex.geometry.mesh._distmesh import _relax

    compiled = _relax._cache_size()
    mesh = triangulate(
        plate_with_holes((0.3, 0.45)), 0.16, fixed_points=PLATE_CORNERS, detect_corners=False
    )
    assert 256 < mesh.n_points <= 512 and 256 < coarse_plate_mesh[0].n_points <= 512
    assert _relax._cache_size() == compiled


def _gmsh_plate(h: float, r: float):
    """gmsh's mesh (OpenCASCADE cut, sizes pinned to h) of the plate minus two discs."""
    import gmsh

    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("plate")
        occ = gmsh.model.occ
        plate = occ.addRectangle(-2.0, -1.0, 0.0, 4.0, 2.0)
        occ.cut([(2, plate)], [(2, occ.addDisk(x, 0.0, 0.0, r, r)) for x in (-1.0, 1.0)])
        occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMin", h)
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.model.mesh.generate(2)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        index = np.full(int(tags.max()) + 1, -1)
        index[tags.astype(np.int64)] = np.arange(tags.size)
        _, nodes = gmsh.model.mesh.getElementsByType(2)  # 3-node triangles
        return coords.reshape(-1, 3)[:, :2], index[nodes.astype(np.int64)].reshape(-1, 3)
    finally:
        gmsh.finalize()


def test_hole_chord_error_against_gmsh(coarse_plate_mesh):
    # optional reference: gmsh meshes the hole curves first, so its chord error is the one
    # an h mesh should have; ours was 3.0x gmsh's on this plate before the boundary was
    # seeded, 1.17x after (the seeded nodes slide a little)
    pytest.importorskip("gmsh", exc_type=ImportError)
    h, r, geom = 0.17, 0.5, plate_with_holes()

    def worst_sag(points, triangles):
        m = TriangleMesh(np.asarray(points, np.float64), np.asarray(triangles))
        p, be = np.asarray(m.points), np.asarray(m.boundary_edges)
        return float(np.max(np.abs(np.asarray(geom.distance(p[be].mean(axis=1))))))

    mesh = coarse_plate_mesh[0]
    ours, theirs = worst_sag(mesh.points, mesh.triangles), worst_sag(*_gmsh_plate(h, r))
    assert theirs > 0.5 * _chord_sag(h, r)  # gmsh's own edges are about h
    assert ours <= 1.3 * theirs and ours <= _chord_sag(1.3 * h, r)


def test_find_corners():
    rect = Rectangle(center=jnp.array([0.3, -0.2]), width=1.0, height=0.6)
    c = np.asarray(find_corners(rect, 0.1))
    truth = np.array(list(itertools.product((-0.2, 0.8), (-0.5, 0.1))))
    assert c.shape == (4, 2)
    np.testing.assert_allclose(np.sort(c, axis=0), np.sort(truth, axis=0), atol=1e-6)
    # a smooth boundary has none, even a small circle
    assert find_corners(Circle(center=ORIGIN, radius=0.3), 0.1).shape == (0, 2)
    with pytest.raises(ValueError, match="spacing must be positive"):
        find_corners(rect, 0.0)


# find_corners(slotted_annulus(), 0.1) as the host-compacting implementation returned it
# before the scan became one jitted kernel (the arc corners are tangent-line estimates,
# 4e-7 from sqrt(0.24); the rewrite must not move them)
SLOT_CORNERS_BEFORE = np.array(
    [
        (-0.1, -0.75),
        (0.09999999999999996, -0.75),
        (-0.1, -0.4898983521845244),
        (0.1, -0.4898983505472217),
        (0.1, 0.4898983505520823),
        (-0.1, 0.4898983521845244),
        (-0.1, 0.75),
        (0.09999999999999996, 0.75),
    ]
)


def _same_points(a, b, atol):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    assert d.min(axis=1).max() < atol and d.min(axis=0).max() < atol


def test_find_corners_matches_previous_output_and_compiles_once():
    from opifex.geometry.mesh._corners import _corner_scan

    _same_points(find_corners(slotted_annulus(), 0.1), SLOT_CORNERS_BEFORE, 1e-12)
    _same_points(
        find_corners(square_minus_disk(), 0.1), list(itertools.product((-1, 1), repeat=2)), 1e-12
    )
    # a new geometry of the same structure reuses the compiled scan
    size = _corner_scan._cache_size()
    moved = Rectangle(center=ORIGIN, width=2.0, height=2.0) - Circle(center=ORIGIN, radius=0.45)
    _same_points(find_corners(moved, 0.1), list(itertools.product((-1, 1), repeat=2)), 1e-12)
    assert _corner_scan._cache_size() == size


def test_size_function_grades_the_mesh():
    disk = Circle(center=ORIGIN, radius=1.0)
    # edges about h (1 + 2 |x - x0|): fine near (1, 0), three times coarser far away
    x0 = jnp.array([1.0, 0.0])
    size = lambda x: 1.0 + 2.0 * jnp.linalg.norm(x - x0[None, :], axis=-1)  # noqa: E731
    mesh = triangulate(disk, 0.06, size_function=size, max_iterations=300)
    p, e = np.asarray(mesh.points), np.asarray(mesh.edges())
    mid = 0.5 * (p[e[:, 0]] + p[e[:, 1]])
    lengths = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    near = np.linalg.norm(mid - np.array([1.0, 0.0]), axis=1) < 0.3
    far = np.linalg.norm(mid - np.array([-1.0, 0.0]), axis=1) < 0.5
    assert np.median(lengths[far]) > 2.0 * np.median(lengths[near])
    np.testing.assert_allclose(float(mesh.area()), math.pi, rtol=2e-2)
    _check_valid_triangulation(mesh, holes=0)
    assert mesh.quality_summary()["radius_ratio_min"] > 0.5


def test_triangle_mesh_orients_and_finds_boundary():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    mesh = TriangleMesh(pts, np.array([[0, 2, 1], [0, 2, 3]]))  # first is clockwise
    np.testing.assert_allclose(mesh.triangle_areas(), [0.5, 0.5])
    # boundary edges run counter-clockwise around the square (region on the left)
    b = np.asarray(mesh.boundary_edges)
    assert {tuple(e) for e in b} == {(0, 1), (1, 2), (2, 3), (3, 0)}
    assert mesh.euler_characteristic() == 1
    with pytest.raises(ValueError, match="triangles must index points"):
        TriangleMesh(pts, np.array([[0, 1, 4]]))
    with pytest.raises(ValueError, match=r"points must be a float array of shape \(n, 2\)"):
        TriangleMesh(np.zeros((4, 3)), np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match="triangles must be an int array"):
        TriangleMesh(pts, np.array([[0.0, 1.0, 2.0]]))


def test_triangulate_rejects_bad_input():
    disk = Circle(center=ORIGIN, radius=1.0)
    with pytest.raises(ValueError, match="h must be a positive float"):
        triangulate(disk, -0.1)
    with pytest.raises(ValueError, match="2D opifex geometry"):
        triangulate(Sphere(center=jnp.zeros(3), radius=1.0), 0.1)
    with pytest.raises(ValueError, match=r"fixed_points must have shape \(k, 2\)"):
        triangulate(disk, 0.1, fixed_points=np.zeros(3))
    with pytest.raises(ValueError, match="too coarse"):
        triangulate(disk, 10.0)


def test_meshio_export(tmp_path, square_mesh):
    meshio = pytest.importorskip("meshio", exc_type=ImportError)
    mesh = square_mesh[0]
    out = tmp_path / "m.vtk"
    mesh.write(out)
    back = meshio.read(out)
    np.testing.assert_allclose(back.points[:, :2], mesh.points)
    assert np.all(back.points[:, 2] == 0)  # written as 3D points with z = 0
    np.testing.assert_array_equal(back.cells_dict["triangle"], mesh.triangles)
    assert list(tmp_path.iterdir()) == [out]  # no temporary left behind
