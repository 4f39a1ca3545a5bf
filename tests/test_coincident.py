"""The coincident-boundary rule (DESIGN.md section 10) and the measure estimates.

Every case here is a domain people build every day whose boundary has pieces carried by more
than one leaf: the flush outer edges of an L made of two rectangles, a flush intersection,
identical operands, a subtracted neighbour touching from outside, boxes stacked with
overlapping coplanar side faces.  Truths are closed forms; sampled measures must be within
4 standard errors and the samples must spread over unit pieces of the boundary in proportion
to their length (chi-square, p > 1e-4).  Before the rule the L's perimeter came out 10.01
instead of 8 and 41 % of its samples fell on the flush 25 %.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from opifex.geometry import (
    Box,
    Circle,
    MeasureEstimate,
    Rectangle,
    Sphere,
    rotate,
    scaled,
    smooth_union,
    tag,
    tagged_boundary_quadrature,
    translate,
)
from opifex.geometry.sampling import csg_boundary_measure_estimate, csg_measure_estimate

N_SAMPLES = 20_000
N_MEASURE = 100_000


@jax.jit
def _sample_and_estimate(g, key):
    """Quadrature and both Monte-Carlo estimates compiled as one program (the suite's time is
    compiles).  The sampling estimators are called directly: for 2D trees of rectangles,
    polygons and circles the public `*_estimate` methods return the exact value (stderr 0)."""
    return (
        g.boundary_quadrature(N_SAMPLES, key),
        csg_boundary_measure_estimate(g, N_MEASURE, key),
        csg_measure_estimate(g, N_MEASURE, key),
    )


def rect(x0, y0, x1, y1):
    return Rectangle(
        center=jnp.array([(x0 + x1) / 2, (y0 + y1) / 2]), width=x1 - x0, height=y1 - y0
    )


def box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return Box(center=jnp.asarray((lo + hi) / 2), size=jnp.asarray(hi - lo))


def _unit_segments(polyline):
    """The closed axis-aligned polyline's edges cut into unit pieces (integer vertices)."""
    pieces = []
    v = np.asarray(polyline, float)
    for a, b in zip(v, np.roll(v, -1, axis=0), strict=True):
        length = round(float(np.abs(b - a).sum()))
        for k in range(length):
            pieces.append((a + (b - a) * k / length, a + (b - a) * (k + 1) / length))
    return pieces


def _piece_of(points, pieces):
    """Index of the unit piece nearest to each point (exact point-segment distance)."""
    a = np.array([p[0] for p in pieces])[None]
    b = np.array([p[1] for p in pieces])[None]
    x = points[:, None, :]
    t = np.clip(np.sum((x - a) * (b - a), -1) / np.sum((b - a) ** 2, -1), 0, 1)
    d = np.linalg.norm(x - (a + t[..., None] * (b - a)), axis=-1)
    return np.argmin(d, axis=1), np.min(d, axis=1)


def _check_uniform(counts, shares, name):
    expected = np.asarray(shares) / np.sum(shares) * np.sum(counts)
    p = stats.chisquare(counts, expected).pvalue
    assert p > 1e-4, f"{name}: per-piece counts {counts} vs expected {expected.round(1)}, p={p:.2e}"


# 2D cases: (geometry, boundary outline as a closed polyline with integer vertices, area)
L_SHAPE = rect(0, 0, 2, 1) | rect(0, 0, 1, 2)
CASES_2D = {
    "L = two rectangles sharing collinear outer edges": (
        L_SHAPE,
        [(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)],
        3.0,
    ),
    "flush intersection": (
        rect(-1, -1, 1, 1) & rect(0, -1, 1, 1),
        [(0, -1), (1, -1), (1, 1), (0, 1)],
        2.0,
    ),
    "A - B, B touching A from outside": (
        rect(-1, -1, 1, 1) - rect(1, -1, 3, 1),
        [(-1, -1), (1, -1), (1, 1), (-1, 1)],
        4.0,
    ),
    "stepped plate with a flush slot cut from its edge": (
        (rect(0, 0, 4, 2) | rect(0, 0, 2, 3)) - rect(3, 0, 4, 1),
        [(0, 0), (3, 0), (3, 1), (4, 1), (4, 2), (2, 2), (2, 3), (0, 3)],
        9.0,
    ),
}


@pytest.mark.parametrize("name", list(CASES_2D))
def test_flush_2d_counted_once_and_uniform(name):
    g, outline, area = CASES_2D[name]
    pieces = _unit_segments(outline)
    perimeter = float(len(pieces))
    key = jax.random.PRNGKey(3)
    s, est, m = _sample_and_estimate(g, key)
    assert abs(float(est.value) - perimeter) < 4 * float(est.stderr), (name, est, perimeter)
    # the quadrature's weights estimate the same perimeter from more proposals
    total = float(np.sum(s.weights))
    assert abs(total - perimeter) < 4 * float(est.stderr), (name, total, perimeter)
    idx, dist = _piece_of(np.asarray(s.points), pieces)
    assert dist.max() < 1e-12, f"{name}: sample {dist.max():.1e} off the boundary"
    _check_uniform(np.bincount(idx, minlength=len(pieces)), np.ones(len(pieces)), name)
    # normals are the outward normals of the piece each sample lies on
    a = np.array([p[0] for p in pieces])[idx]
    b = np.array([p[1] for p in pieces])[idx]
    tangent = b - a
    v, w = np.asarray(outline, float), np.roll(np.asarray(outline, float), -1, 0)
    outline_ccw = np.sum(v[:, 0] * w[:, 1] - v[:, 1] * w[:, 0]) > 0
    outward = np.stack([tangent[:, 1], -tangent[:, 0]], -1) * (1 if outline_ccw else -1)
    np.testing.assert_allclose(np.asarray(s.normals), outward, atol=1e-12, err_msg=name)
    assert abs(float(m.value) - area) < 4 * float(m.stderr) + 1e-12, (name, m, area)


def test_identical_circles_counted_once_posed_and_scaled():
    c = Circle(center=jnp.array([0.3, -0.2]), radius=0.7)
    c0 = Circle(center=jnp.zeros(2), radius=0.7)  # rotating it about the origin leaves it
    key = jax.random.PRNGKey(4)
    for g, r in (
        (c | c, 0.7),
        (scaled(rotate(c0, 0.4) & translate(c0, jnp.zeros(2)), 2.0), 1.4),
    ):
        s, est, m = _sample_and_estimate(g, key)
        assert abs(float(est.value) - 2 * np.pi * r) < 4 * float(est.stderr), (g, est)
        assert abs(float(np.sum(s.weights)) - 2 * np.pi * r) < 4 * float(est.stderr)
        # x . n is constant on a circle about its centre, but c is the box centre: small SE
        assert abs(float(m.value) - np.pi * r**2) < 4 * float(m.stderr) + 1e-9, (g, m)


def test_tags_follow_the_first_leaf_on_a_flush_piece():
    g = tag(rect(0, 0, 2, 1), "a") | tag(rect(0, 0, 1, 2), "b")
    key = jax.random.PRNGKey(5)
    # "a" owns its whole outline except the edge inside "b": 2 + 1 + 1 + 1; "b" the rest
    for name, truth in (("a", 5.0), ("b", 3.0)):
        s = tagged_boundary_quadrature(g, name, N_SAMPLES, key)
        total = float(np.sum(s.weights))
        assert abs(total - truth) < 0.03 * truth, (name, total, truth)
        pts = np.asarray(s.points)
        if name == "b":  # none of b's samples on the flush edges a carries
            assert not np.any((pts[:, 1] < 1e-12) | ((pts[:, 0] < 1e-12) & (pts[:, 1] < 1)))


# 3D: (geometry, exact surface area, exact volume)
CASES_3D = {
    "boxes stacked with overlapping coplanar sides": (
        # one 1 x 1 x 3 column; before the rule the sides of the overlap counted twice: 18
        box([0, 0, 0], [1, 1, 2]) | box([0, 0, 1], [1, 1, 3]),
        14.0,
        3.0,
    ),
    "box minus a flush neighbour": (
        box([0, 0, 0], [2, 2, 2]) - box([2, 0, 0], [4, 2, 2]),
        24.0,
        8.0,
    ),
    "sphere | sphere": (
        Sphere(center=jnp.array([0.1, 0.0, 0.0]), radius=0.8)
        | Sphere(center=jnp.array([0.1, 0.0, 0.0]), radius=0.8),
        4 * np.pi * 0.64,
        4 / 3 * np.pi * 0.512,
    ),
}


@pytest.mark.parametrize("name", list(CASES_3D))
def test_flush_3d_counted_once(name):
    g, area, volume = CASES_3D[name]
    key = jax.random.PRNGKey(6)
    s, est, m = _sample_and_estimate(g, key)
    assert abs(float(est.value) - area) < 4 * float(est.stderr) + 1e-9, (name, est, area)
    assert abs(float(np.sum(s.weights)) - area) < 4 * float(est.stderr) + 1e-9, name
    assert float(np.max(np.abs(np.asarray(g.distance(s.points))))) < 1e-12
    assert abs(float(m.value) - volume) < 4 * float(m.stderr) + 1e-9, (name, m, volume)


def test_stacked_boxes_side_faces_sampled_uniformly():
    g = CASES_3D["boxes stacked with overlapping coplanar sides"][0]
    pts = np.asarray(_sample_and_estimate(g, jax.random.PRNGKey(7))[0].points)  # compiled above
    side = (np.abs(pts[:, 0]) < 1e-12) | (np.abs(pts[:, 0] - 1) < 1e-12)
    side |= (np.abs(pts[:, 1]) < 1e-12) | (np.abs(pts[:, 1] - 1) < 1e-12)
    # the sides' height [0, 3] in three bands, the middle one carried by both boxes
    z = pts[side, 2]
    counts = np.histogram(z, bins=[0, 1, 2, 3])[0]
    _check_uniform(counts, [1, 1, 1], "stacked boxes' sides")
    caps = np.sum(~side)
    # caps: 2 of the 14 units of area
    p = 2 / 14
    assert abs(caps / N_SAMPLES - p) < 4 * np.sqrt(p * (1 - p) / N_SAMPLES)


def test_standard_errors_are_honest():
    """Over 24 keys the z-scores of the estimates have mean square ~ 1."""
    g = rect(0, 0, 2, 1) | rect(0, 0, 1, 2) | Circle(center=jnp.array([2.0, 2.0]), radius=0.5)
    # the disc meets the L only at... nowhere: it is disjoint, so the truth is additive
    area, perimeter = 3.0 + np.pi * 0.25, 8.0 + np.pi
    keys = jax.random.split(jax.random.PRNGKey(8), 24)
    both = jax.jit(
        lambda k: (csg_measure_estimate(g, 2000, k), csg_boundary_measure_estimate(g, 2000, k))
    )
    za, zb = [], []
    for k in keys:
        m, b = both(k)
        za.append((float(m.value) - area) / float(m.stderr))
        zb.append((float(b.value) - perimeter) / float(b.stderr))
    for z in (np.asarray(za), np.asarray(zb)):
        assert 0.4 < np.mean(z**2) < 2.0, z  # chi-square(24)/24 lies in this range w.p. > 0.99


def test_measure_estimate_gradient_is_the_shape_derivative():
    """d/dr of the area of a square minus a disc centred on its edge is -pi r (half the
    disc's circumference), estimated on the kept boundary points."""
    key = jax.random.PRNGKey(9)
    n = 100_000

    def area(r, cx):
        g = rect(-1, -1, 1, 1) - Circle(center=jnp.array([cx, 0.0]), radius=r)
        return csg_measure_estimate(g, n, key).value

    r = 0.5
    d_r, d_cx = jax.grad(area, argnums=(0, 1))(r, 1.0)
    # the estimate counts kept arc points: binomial with p = arc / total leaf length
    total = 8 + 2 * np.pi * r
    p = np.pi * r / total
    se = total * np.sqrt(p * (1 - p) / n)
    assert abs(float(d_r) + np.pi * r) < 4 * se, (float(d_r), -np.pi * r, se)
    # moving the disc outward along x uncovers area at rate 2r (the chord it crosses)
    assert abs(float(d_cx) - 2 * r) < 4 * total * np.sqrt(1.0 / n), float(d_cx)


def test_exact_measures_and_errors():
    c = Circle(center=jnp.array([0.2, 0.1]), radius=0.5)
    key = jax.random.PRNGKey(0)
    for g, area, perim in (
        (c, np.pi * 0.25, np.pi),
        (rotate(c, 0.7), np.pi * 0.25, np.pi),
        (scaled(c, 3.0), 9 * np.pi * 0.25, 3 * np.pi),
        (tag(translate(c, jnp.ones(2)), "wall"), np.pi * 0.25, np.pi),
    ):
        np.testing.assert_allclose(float(g.measure), area, rtol=1e-14)
        np.testing.assert_allclose(float(g.boundary_measure), perim, rtol=1e-14)
        est = g.measure_estimate(10, key)
        assert isinstance(est, MeasureEstimate) and float(est.stderr) == 0.0
        np.testing.assert_allclose(float(est.value), area, rtol=1e-14)
    # exact for 2D trees of rectangles, polygons and circles (tests/test_planar_measure.py)
    np.testing.assert_allclose(float(L_SHAPE.measure), 3.0, rtol=1e-14)
    stacked = CASES_3D["boxes stacked with overlapping coplanar sides"][0]
    for g in (stacked, smooth_union(c, translate(c, jnp.ones(2)), 0.1)):
        with pytest.raises(ValueError, match="measure_estimate"):
            _ = g.measure
        with pytest.raises(ValueError, match="boundary_measure_estimate"):
            _ = g.boundary_measure
    with pytest.raises(ValueError, match="n_points"):
        L_SHAPE.measure_estimate(0, key)


def test_smooth_blend_estimates_agree_with_the_sharp_limit():
    """A smooth union of far-apart discs is their sharp union: exact truths."""
    a = Circle(center=jnp.array([0.0, 0.0]), radius=0.5)
    b = Circle(center=jnp.array([2.0, 0.0]), radius=0.5)
    g = smooth_union(a, b, 0.05)
    key = jax.random.PRNGKey(10)
    m = g.measure_estimate(200_000, key)
    assert abs(float(m.value) - 2 * np.pi * 0.25) < 4 * float(m.stderr), m
    p = g.boundary_measure_estimate(400_000, key)
    assert abs(float(p.value) - 2 * np.pi) < 4 * float(p.stderr) + 1e-3, p
