"""Polygon: simple-polygon validation, exact SDF and its one-sided gradient at vertices.

Truth comes from outside the library: shapely (distance to the ring, containment, area,
length, `is_simple`) where installed, closed-form areas and perimeters of the hand-built
outlines, and an independent NumPy construction of the vertex bisectors.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from opifex.geometry import Polygon, Rectangle
from opifex.geometry.mesh import find_corners, triangulate


def _pts(text: str) -> list[tuple[float, float]]:
    """ "x,y x,y ..." -> vertex list (keeps the outlines below one line each)."""
    return [tuple(float(c) for c in p.split(",")) for p in text.split()]


# Outlines with collinear edges that are not adjacent (the gap between them is outside or
# inside the polygon), which the constructor used to refuse as "edges intersect"; with their
# exact area and perimeter.
OUTLINES = {
    "U": (_pts("0,0 3,0 3,2 2,2 2,1 1,1 1,2 0,2"), 5.0, 12.0),
    "T": (_pts("0,2 0,3 3,3 3,2 2,2 2,0 1,0 1,2"), 5.0, 12.0),
    "E": (_pts("0,0 3,0 3,1 1,1 1,2 3,2 3,3 1,3 1,4 3,4 3,5 0,5"), 11.0, 24.0),
    "ziggurat": (_pts("0,0 5,0 5,1 4,1 4,2 3,2 3,3 2,3 2,2 1,2 1,1 0,1"), 9.0, 16.0),
    "staircase": (_pts("0,0 3,0 3,1 2,1 2,2 1,2 1,3 0,3"), 6.0, 12.0),
    # 180-degree vertices: consecutive collinear edges going on in the same direction
    "square_with_midpoints": (_pts("0,0 1,0 2,0 2,1 2,2 1,2 0,2 0,1"), 4.0, 8.0),
    "L": (_pts("0,0 2,0 2,1 1,1 1,2 0,2"), 3.0, 8.0),
    # a sliver with two tips of 1.1 degrees, where the bisector is far from either normal
    # (and two 180-degree vertices, which make it share the 5-vertex kernels)
    "sliver": (
        _pts("0,0 0.25,0 0.75,0 1,0 0.5,0.01"),
        0.005,
        1.0 + 2.0 * float(np.hypot(0.5, 0.01)),
    ),
}


def _star(rng, n):
    """Star-shaped about the origin, hence simple: one random angle in each of n equal
    sectors (consecutive gaps below pi for n >= 4, so the origin sees every edge), random
    radii."""
    angles = 2 * np.pi * (np.arange(n) + rng.uniform(0.0, 0.9, n)) / n
    radii = rng.uniform(0.3, 1.0, n)
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], -1)


def _ziggurat(rng, k):
    """Orthogonal stepped pyramid of k levels: at each inner level the left and the right step
    lie on one line with a gap between them.  Vertices (counter-clockwise), exact area and
    perimeter (the horizontal edges add up to twice the base, the vertical ones to twice the
    height)."""
    y = np.concatenate([[0.0], np.cumsum(rng.uniform(0.2, 1.0, k))])
    left = np.cumsum(rng.uniform(0.1, 0.5, k))
    steps = np.concatenate([np.cumsum(rng.uniform(0.1, 0.5, k - 1)[::-1])[::-1], [0.0]])
    right = left[-1] + rng.uniform(0.2, 1.0) + steps
    verts = [(left[0], 0.0), (right[0], 0.0)]
    for m in range(k):
        verts += [(right[m], y[m + 1])] + ([(right[m + 1], y[m + 1])] if m + 1 < k else [])
    for m in range(k - 1, -1, -1):
        verts += [(left[m], y[m + 1])] + ([(left[m], y[m])] if m > 0 else [])
    area = float(np.sum((right - left) * np.diff(y)))
    return np.asarray(verts), area, 2.0 * (right[0] - left[0]) + 2.0 * y[-1]


def _comb(rng, pattern):
    """Orthogonal comb: a base of len(pattern) columns of random widths whose tops are at the
    heights levels[pattern] (equal neighbours give 180-degree vertices, equal non-neighbours
    collinear edges with a gap).  Vertices (counter-clockwise), exact area and perimeter."""
    levels = np.sort(rng.uniform(0.3, 2.0, max(pattern) + 1))
    h = levels[np.asarray(pattern)]
    x = np.concatenate([[0.0], np.cumsum(rng.uniform(0.2, 1.0, len(h)))])
    m = len(h)
    verts = [(0.0, 0.0), (x[m], 0.0), (x[m], h[m - 1])]
    for k in range(m - 1, 0, -1):
        verts.append((x[k], h[k]))
        if h[k - 1] != h[k]:
            verts.append((x[k], h[k - 1]))
    verts.append((0.0, h[0]))
    area = float(np.sum(np.diff(x) * h))
    perimeter = 2 * x[m] + h[0] + h[-1] + float(np.sum(np.abs(np.diff(h))))
    return np.asarray(verts), area, perimeter


def _random_polygons(seed=0):
    """Random simple polygons, convex and not, both orientations, with exact area and
    perimeter where a closed form exists (None otherwise).  All have 5 or 12 vertices, so
    the jitted kernels below compile twice, not once per polygon; 12 > 8 also takes the
    non-unrolled path of the nearest-edge selection."""
    rng = np.random.default_rng(seed)
    out = [(_star(rng, n), None, None) for n in (5, 5, 5, 12, 12, 12)]
    out += [_ziggurat(rng, 3) for _ in range(3)]
    # 12 vertices each: all columns differ, or two pairs of equal neighbours (180 degrees)
    for pattern in ([0, 1, 0, 1, 0], [0, 2, 1, 2, 0], [0, 0, 1, 2, 2, 1]):
        out.append(_comb(rng, pattern))
    assert {len(v) for v, _, _ in out} == {5, 12}
    return out + [(v[::-1].copy(), a, p) for v, a, p in out]


_distance = jax.jit(lambda g, x: g.distance(x))
_gradient = jax.jit(jax.vmap(jax.grad(lambda x, g: g.distance(x)), (0, None)))


def _bisectors(v):
    """Unit bisector of the two outward edge normals at each vertex, in NumPy."""
    e = np.roll(v, -1, axis=0) - v
    ccw = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]) > 0
    n = np.stack([e[:, 1], -e[:, 0]], -1) * (1.0 if ccw else -1.0)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    b = n + np.roll(n, 1, axis=0)
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def _turning_vertices(v, degrees=20.0):
    """Vertices where the boundary turns by more than `degrees` (the corners)."""
    e_in, e_out = v - np.roll(v, 1, axis=0), np.roll(v, -1, axis=0) - v
    cos = np.sum(e_in * e_out, 1) / np.linalg.norm(e_in, axis=1) / np.linalg.norm(e_out, axis=1)
    return v[cos < np.cos(np.deg2rad(degrees))]


def _same_point_sets(found, truth, atol):
    found, truth = np.asarray(found, float).reshape(-1, 2), np.asarray(truth, float)
    assert found.shape == truth.shape, (found, truth)
    d = np.linalg.norm(found[:, None] - truth[None], axis=-1)
    assert d.min(axis=1).max() < atol and d.min(axis=0).max() < atol, (found, truth)


# ---------------------------------------------------------------- construction and measure


@pytest.mark.parametrize("name", sorted(OUTLINES))
def test_outlines_with_collinear_edges_construct_and_measure_exactly(name):
    verts, area, perimeter = OUTLINES[name]
    for v in (np.asarray(verts, float), np.asarray(verts[::-1], float)):
        p = Polygon(jnp.asarray(v))
        np.testing.assert_allclose(float(p.measure), area, rtol=1e-15)
        np.testing.assert_allclose(float(p.boundary_measure), perimeter, rtol=1e-15)


def test_random_polygons_measure_exactly():
    shapely = pytest.importorskip("shapely")
    for v, area, perimeter in _random_polygons():
        p = Polygon(jnp.asarray(v))
        ref = shapely.Polygon(v)
        np.testing.assert_allclose(float(p.measure), ref.area, rtol=1e-13)
        np.testing.assert_allclose(float(p.boundary_measure), ref.length, rtol=1e-13)
        if area is not None:
            np.testing.assert_allclose(float(p.measure), area, rtol=1e-13)
            np.testing.assert_allclose(float(p.boundary_measure), perimeter, rtol=1e-13)


BAD = [
    # a bowtie: its two long edges cross
    (
        [(0, 0), (1, 1), (1, 0), (0, 1)],
        r"simple polygon: edge 0 \(v0-v1\) crosses edge 2 \(v2-v3\)",
    ),
    # the notch's floor runs back along the bottom edge
    (
        [(0, 0), (3, 0), (3, 1), (2, 1), (2, 0), (1, 0), (1, -1), (0, -1)],
        r"edge 0 \(v0-v1\) overlaps edge 4 \(v4-v5\) \(collinear\)",
    ),
    # a reflex vertex pushed down onto the bottom edge
    ([(0, 0), (4, 0), (4, 2), (2, 0), (0, 2)], r"vertex v3 lies on edge 0 \(v0-v1\)"),
    # two non-adjacent vertices at the same point (a figure of eight through (1, 1))
    ([(0, 0), (2, 0), (1, 1), (2, 2), (0, 2), (1, 1)], r"vertex v5 lies on edge 1 \(v1-v2\)"),
    # an edge doubling back on the previous one (a spike of zero width)
    (
        [(0, 0), (2, 0), (2, 1), (3, 1), (2, 1), (2, 2), (0, 2)],
        r"edge 2 \(v2-v3\) folds back onto edge 3 \(v3-v4\)",
    ),
    ([(0, 0), (1, 1), (2, 2)], r"all be collinear \(zero-area polygon\)"),
    ([(0, 0), (1, 1), (3, 3), (2, 2)], r"all be collinear \(zero-area polygon\)"),
    ([(0, 0), (1, 0), (1, 0), (0, 1)], r"zero-length edge 1 \(v1-v2\)"),
    ([(0, 0), (1, 0), (np.nan, 1)], "must be finite"),
    ([(0, 0), (1, 0), (np.inf, 1)], "must be finite"),
]


@pytest.mark.parametrize("verts, match", BAD)
def test_invalid_polygons_are_refused_naming_the_edges(verts, match):
    with pytest.raises(ValueError, match=match):
        Polygon(jnp.asarray(verts, float))


def test_rotated_outlines_keep_their_verdicts():
    """Rotated, the collinear edges and 180-degree vertices are collinear only to round-off:
    the outlines must still be accepted and measure the same, and the crossing, overlapping,
    figure-of-eight and fold-back cases still refused.  (The vertex-on-edge case is not
    here: rotated, the vertex ends up a round-off off the edge, and the rotated polygon is
    then simple in exact arithmetic, as shapely agrees.)"""
    rng = np.random.default_rng(5)
    for _ in range(20):
        theta = rng.uniform(0.0, 2 * np.pi)
        rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        shift, scale = rng.uniform(-10.0, 10.0, 2), rng.uniform(0.1, 10.0)
        # the shoelace sum cancels terms of the size of the squared coordinates
        atol = 1e-14 * (np.abs(shift).max() + 5 * scale) ** 2
        for verts, area, perimeter in OUTLINES.values():
            p = Polygon(jnp.asarray(np.asarray(verts) @ rot.T * scale + shift))
            np.testing.assert_allclose(float(p.measure), area * scale**2, atol=atol)
            np.testing.assert_allclose(float(p.boundary_measure), perimeter * scale, rtol=1e-12)
        for k in (0, 1, 3, 4):
            with pytest.raises(ValueError, match="simple polygon"):
                Polygon(jnp.asarray(np.asarray(BAD[k][0], float) @ rot.T * scale + shift))


def test_simple_test_agrees_with_shapely_on_degenerate_grid_polygons():
    """Random polygons on a 4 x 4 integer grid are full of exact collinearities, shared
    vertices and touching edges: accepted exactly when shapely calls the ring simple and
    the area positive."""
    shapely = pytest.importorskip("shapely")
    rng = np.random.default_rng(1)
    accepted = refused = 0
    for _ in range(1500):
        v = rng.integers(0, 4, (int(rng.integers(3, 8)), 2)).astype(float)
        if np.any(np.all(v == np.roll(v, -1, axis=0), axis=1)):
            continue  # shapely drops repeated points; refused above as zero-length edges
        simple = shapely.LinearRing(v).is_simple and shapely.Polygon(v).area > 0
        try:
            Polygon(jnp.asarray(v))
            ok = True
        except ValueError:
            ok = False
        assert ok == simple, v
        accepted += ok
        refused += not ok
    assert accepted > 200 and refused > 200  # both outcomes well represented


def test_large_polygon_check_is_fast_enough():
    import time

    n = 3000
    t = 2 * np.pi * np.arange(n) / n
    v = np.stack([np.cos(t), np.sin(t)], -1)
    start = time.perf_counter()
    Polygon(jnp.asarray(v))
    assert time.perf_counter() - start < 10.0  # about 0.6 s on one core
    # two neighbours swapped: the chords v[n-4]-v[n-2] and v[n-3]-v[n-1] of the circle cross
    v[[-3, -2]] = v[[-2, -3]]
    with pytest.raises(ValueError, match=r"edge 2996 \(v2996-v2997\) crosses edge 2998"):
        Polygon(jnp.asarray(v))


def test_traced_vertices_skip_the_host_check():
    bowtie = jnp.array([[0.0, 0], [1, 1], [1, 0], [0, 1]])
    d = jax.jit(lambda v: Polygon(v).distance(jnp.array([0.5, 0.2])))(bowtie)
    assert np.isfinite(float(d))


# ---------------------------------------------------------------- SDF against shapely


def _test_points(rng, v, n=300):
    """Uniform points around the polygon, points on the lines through the edges (where the
    crossing-number test meets vertices and collinear edges) and points near vertices."""
    lo, hi = v.min(0) - 0.5, v.max(0) + 0.5
    e = np.roll(v, -1, axis=0) - v
    i = rng.integers(0, len(v), n)
    return np.concatenate(
        [
            rng.uniform(lo, hi, (n, 2)),
            v[i] + rng.uniform(-1.0, 2.0, n)[:, None] * e[i],
            v[i] + rng.normal(scale=1e-3, size=(n, 2)),
            np.stack([rng.uniform(lo[0], hi[0], n), v[i, 1]], -1),  # rays through vertices
        ]
    )


def test_sdf_gradient_and_vertex_normals_match_shapely():
    """Distance to the ring with the sign of containment (shapely) to 1e-12; the gradient
    off the boundary is the signed unit vector from the nearest boundary point; at every
    vertex the gradient is the outward bisector of the edge normals: unit, the bisector
    (computed in NumPy), and stepping along it leaves the polygon (shapely again)."""
    shapely = pytest.importorskip("shapely")
    rng = np.random.default_rng(3)
    cases = [np.asarray(o[0], float) for o in OUTLINES.values()]
    cases += [c[::-1].copy() for c in cases] + [v for v, _, _ in _random_polygons()]
    for v in cases:
        ring, region = shapely.LinearRing(v), shapely.Polygon(v)
        x = _test_points(rng, v)
        m, nv = len(x), len(v)
        pts = shapely.points(x)
        inside = shapely.contains_xy(region, x[:, 0], x[:, 1])
        truth = np.where(inside, -1.0, 1.0) * shapely.distance(ring, pts)
        p = Polygon(jnp.asarray(v))
        # the vertices ride along three times, so that the second call below has the same
        # shape: the kernels compile once per vertex count
        probe = np.concatenate([x, v, v, v])
        d, g = np.asarray(_distance(p, jnp.asarray(probe))), np.asarray(_gradient(probe, p))
        np.testing.assert_allclose(d[:m], truth, atol=1e-12)
        # the exact SDF's gradient, away from the boundary (ill-posed at round-off distance)
        near = np.asarray(shapely.get_coordinates(shapely.shortest_line(ring, pts)))[::2]
        off = np.abs(truth) > 1e-6
        np.testing.assert_allclose(g[:m][off], (x - near)[off] / truth[off, None], atol=1e-8)
        # at the vertices: value exactly 0, gradient the unit outward bisector
        normal = g[m : m + nv]
        assert np.all(d[m:] == 0) and np.all(np.isfinite(normal))
        np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(np.sum(normal * _bisectors(v), axis=1), 1.0, atol=1e-12)
        scale = np.ptp(v, axis=0).max()
        steps = [v + t * scale * normal for t in (1e-9, 1e-4)]
        moved = np.asarray(_distance(p, jnp.asarray(np.concatenate([x, v, *steps]))))[m + nv :]
        q = np.concatenate(steps)
        assert np.all(moved > 0) and not np.any(shapely.contains_xy(region, q[:, 0], q[:, 1]))


def test_ray_through_a_vertex_is_counted_once():
    # Regression: the crossing-number test compared against v + (w - v) instead of the next
    # vertex w; here v8.y + (v0.y - v8.y) != v0.y, so the ray from x through v0 counted both
    # edges at v0 and x, 0.14 outside, came out inside.
    v = np.array(
        [
            [0.47110185699160223, 0.36777786860723843],
            [0.22898935343873664, 0.6975236495115956],
            [-0.6595592401717926, 0.7470799808061424],
            [-0.8973854677667775, 0.35284242068523314],
            [-0.6220314642368212, 0.0004071954814888432],
            [-0.5718380804077694, -0.6021480684192517],
            [0.5814774537291969, -0.2864295350040427],
            [0.6266545363737079, -0.23853546311117085],
            [0.815684732634904, -0.2392559368015891],
        ]
    )
    x = jnp.array([-1.0409614762527275, 0.36777786860723843])
    assert v[8, 1] + (v[0, 1] - v[8, 1]) != v[0, 1]
    np.testing.assert_allclose(float(Polygon(jnp.asarray(v)).distance(x)), 0.1443507458151447)


# ---------------------------------------------------------------- vertex gradients


def _d(x, verts):
    return Polygon(verts).distance(x)


_jacobians = jax.jit(
    lambda x, verts: (jax.jacfwd(_d, (0, 1))(x, verts), jax.jacrev(_d, (0, 1))(x, verts))
)


@pytest.mark.parametrize("orientation", [1, -1])
def test_vertex_gradient_forward_equals_reverse_and_reaches_the_vertices(orientation):
    v = np.asarray(OUTLINES["L"][0], float)[::orientation].copy()  # one reflex vertex
    b = _bisectors(v)
    for k in range(len(v)):
        fwd, rev = _jacobians(jnp.asarray(v[k]), jnp.asarray(v))
        np.testing.assert_allclose(fwd[0], rev[0], atol=1e-15)
        np.testing.assert_allclose(fwd[1], rev[1], atol=1e-15)
        np.testing.assert_allclose(fwd[0], b[k], atol=1e-15)
        # d ~ b . (x - v_k): moving v_k moves the cone tip, the other vertices pivot the edges
        want = np.zeros_like(v)
        want[k] = -b[k]
        np.testing.assert_allclose(fwd[1], want, atol=1e-15)
    # the public normal is that gradient, unit and outward at every vertex
    np.testing.assert_allclose(Polygon(jnp.asarray(v)).compute_normal(v), b, atol=1e-15)


def test_gradients_with_respect_to_the_vertices_are_finite():
    v = jnp.asarray(OUTLINES["U"][0], float)
    probes = jnp.concatenate([v, 0.5 * (v + jnp.roll(v, -1, axis=0)), jnp.array([[1.5, 1.5]])])

    def scalar(verts):
        p = Polygon(verts)
        # distances at vertices, on edges and outside; normals at the vertices (second
        # derivatives of the SDF); the exact measures
        return (
            jnp.sum(p.distance(probes))
            + jnp.sum(p.compute_normal(v) * jnp.array([[0.3, 0.7]]))
            + p.measure
            + p.boundary_measure
        )

    g = np.asarray(jax.jit(jax.grad(scalar))(v))
    assert np.all(np.isfinite(g)) and np.any(g != 0)


# ---------------------------------------------------------------- corners and meshing


def test_find_corners_finds_every_polygon_corner():
    # one compilation of the corner scan per vertex count and candidate bucket: the L at the
    # meshing test's spacing (shared with it), the rest with 8 vertices; the square's
    # 180-degree midpoints must not be reported
    # (scaled to about 1.5 across: 300-500 boundary-band nodes, one padding bucket)
    cases = [(np.asarray(OUTLINES["L"][0], float), 0.2)] + [
        (np.asarray(OUTLINES[k][0], float) * scale, 0.1)
        for k, scale in (("square_with_midpoints", 0.75), ("U", 0.5), ("staircase", 0.5))
    ]
    for v, spacing in cases:
        truth = _turning_vertices(v)
        for w in (v, v[::-1].copy()):
            _same_point_sets(find_corners(Polygon(jnp.asarray(w)), spacing), truth, 1e-9)


def test_l_polygon_meshes_like_its_union_of_rectangles():
    h = 0.2
    polygon = Polygon(jnp.asarray(OUTLINES["L"][0], float))
    twin = Rectangle(center=jnp.array([1.0, 0.5]), width=2.0, height=1.0) | Rectangle(
        center=jnp.array([0.5, 1.0]), width=1.0, height=2.0
    )
    (mesh, stats), (twin_mesh, twin_stats) = (
        triangulate(g, h, return_stats=True) for g in (polygon, twin)
    )
    q, tq = mesh.quality_summary(), twin_mesh.quality_summary()
    assert stats.converged and twin_stats.converged
    assert stats.steps <= twin_stats.steps + 20
    assert q["min_angle_min"] > 30.0 and q["min_angle_min"] > tq["min_angle_min"] - 1.0
    assert q["radius_ratio_min"] > 0.6
    # the six corners are nodes, so the mesh covers the L exactly
    p = np.asarray(mesh.points)
    for corner in OUTLINES["L"][0]:
        assert np.min(np.linalg.norm(p - np.asarray(corner, float), axis=1)) < 1e-9
    np.testing.assert_allclose(float(mesh.area()), 3.0, rtol=1e-12)
