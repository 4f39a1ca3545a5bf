"""Property tests (hypothesis): for random shapes and points, the SDF sign agrees with an
independent inside test, the SDF is 1-Lipschitz, boundary samples lie on the boundary, CSG
`contains` is set logic, and posing/scaling commute with distances as rigid motions should."""

from __future__ import annotations

import _truth as truth
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings, strategies as st

from opifex.geometry import (
    Box,
    Capsule,
    Circle,
    Ellipse,
    Polygon,
    Rectangle,
    Sphere,
    Torus,
    difference,
    intersection,
    posed,
    scaled,
    union,
)

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True)
coord = st.floats(-2.0, 2.0)
size = st.floats(0.2, 2.0)
seed = st.integers(0, 2**31 - 1)


@st.composite
def shape_2d(draw):
    kind = draw(st.sampled_from(["circle", "rectangle", "ellipse", "polygon", "capsule"]))
    c = np.array([draw(coord), draw(coord)])
    if kind == "circle":
        r = draw(size)
        return Circle(jnp.asarray(c), r), truth.circle(c, r, 8)[1]
    if kind == "rectangle":
        w, h = draw(size), draw(size)
        return Rectangle(jnp.asarray(c), w, h), truth.rectangle(c, w, h, 8)[1]
    if kind == "ellipse":
        a, b = draw(size), draw(size)
        return Ellipse(jnp.asarray(c), jnp.array([a, b])), truth.ellipse(c, a, b, 8)[1]
    if kind == "capsule":
        e = c + np.array([draw(coord), draw(coord)])
        r = draw(size)
        return Capsule(jnp.asarray(c), jnp.asarray(e), r), truth.capsule(c, e, r, 8)[1]
    # a star-shaped polygon: sorted angles with random radii is always simple
    n = draw(st.integers(3, 12))
    angles = np.sort(np.random.default_rng(draw(seed)).uniform(0, 2 * np.pi, n))
    angles += np.arange(n) * 1e-3  # keep them distinct
    radii = np.random.default_rng(draw(seed)).uniform(0.3, 2.0, n)
    v = c + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], -1)
    if draw(st.booleans()):
        v = v[::-1]
    return Polygon(jnp.asarray(v)), truth.polygon(v, 2)[1]


def _points(key_seed, n=64, dim=2, spread=4.0):
    return np.random.default_rng(key_seed).uniform(-spread, spread, size=(n, dim))


@SETTINGS
@given(shape_2d(), seed)
def test_sign_agrees_with_independent_inside_test(case, s):
    shape, inside = case
    x = _points(s)
    d = np.asarray(shape.distance(jnp.asarray(x)))
    clear = np.abs(d) > 1e-9
    np.testing.assert_array_equal((d <= 0)[clear], inside(x)[clear])


@SETTINGS
@given(shape_2d(), seed)
def test_sdf_is_one_lipschitz(case, s):
    shape, _ = case
    x, y = _points(s), _points(s + 1)
    dx, dy = shape.distance(jnp.asarray(x)), shape.distance(jnp.asarray(y))
    assert np.all(np.abs(np.asarray(dx - dy)) <= np.linalg.norm(x - y, axis=1) + 1e-9)


@SETTINGS
@given(shape_2d(), seed)
def test_boundary_samples_are_on_the_boundary(case, s):
    import jax

    shape, _ = case
    q = shape.boundary_quadrature(64, jax.random.PRNGKey(s))
    np.testing.assert_allclose(shape.distance(q.points), 0.0, atol=1e-9)
    np.testing.assert_allclose(q.weights.sum(), shape.boundary_measure, rtol=1e-12)
    x = shape.sample_interior(64, jax.random.PRNGKey(s))
    assert bool(np.all(np.asarray(shape.distance(x)) <= 1e-12))


@SETTINGS
@given(shape_2d(), shape_2d(), seed)
def test_csg_contains_is_set_logic(first, second, s):
    (a, _), (b, _) = first, second
    x = jnp.asarray(_points(s))
    ina, inb = np.asarray(a.contains(x)), np.asarray(b.contains(x))
    np.testing.assert_array_equal(union(a, b).contains(x), ina | inb)
    np.testing.assert_array_equal(intersection(a, b).contains(x), ina & inb)
    np.testing.assert_array_equal(difference(a, b).contains(x), ina & ~inb)
    for g in (union(a, b), intersection(a, b), difference(a, b)):
        y = jnp.asarray(_points(s + 1))
        assert np.all(
            np.abs(np.asarray(g.distance(x) - g.distance(y)))
            <= np.linalg.norm(np.asarray(x - y), axis=1) + 1e-9
        )


@SETTINGS
@given(shape_2d(), st.floats(-np.pi, np.pi), coord, coord, st.floats(0.3, 3.0), seed)
def test_rigid_motion_and_scaling_transport_distances(case, angle, tx, ty, factor, s):
    shape, _ = case
    t = jnp.array([tx, ty])
    moved = posed(shape, angle, t)
    rot = jnp.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    x = jnp.asarray(_points(s))
    np.testing.assert_allclose(
        moved.distance(x @ rot.T + t[None, :]), shape.distance(x), atol=1e-12
    )
    np.testing.assert_allclose(
        scaled(shape, factor).distance(factor * x),
        factor * shape.distance(x),
        rtol=1e-12,
        atol=1e-12,
    )


@SETTINGS
@given(st.floats(0.5, 2.0), st.floats(0.05, 0.45), coord, seed)
def test_3d_shapes_lipschitz_and_sign(big, ratio, cz, s):
    small = big * ratio
    torus = Torus(jnp.array([0.0, 0.0, cz]), big, small)
    ball = Sphere(jnp.array([0.0, 0.0, cz]), big)
    box = Box(jnp.array([0.0, 0.0, cz]), jnp.array([big, small * 2, big]))
    x, y = _points(s, dim=3), _points(s + 1, dim=3)
    for g, inside in [
        (torus, truth.torus(np.array([0.0, 0.0, cz]), big, small, np.array([0, 0, 1.0]), 4)[1]),
        (ball, truth.sphere(np.array([0.0, 0.0, cz]), big, 8)[1]),
        (box, truth.box(np.array([0.0, 0.0, cz]), np.array([big, small * 2, big]), 2)[1]),
    ]:
        dx, dy = np.asarray(g.distance(jnp.asarray(x))), np.asarray(g.distance(jnp.asarray(y)))
        assert np.all(np.abs(dx - dy) <= np.linalg.norm(x - y, axis=1) + 1e-9)
        clear = np.abs(dx) > 1e-9
        np.testing.assert_array_equal((dx <= 0)[clear], inside(x)[clear])
