"""Algebraic / PCA initialisers and multi-primitive RANSAC (fitting._init_shapes, _ransac)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fitting._init_shapes import (
    fit_circle_algebraic,
    fit_sphere_algebraic,
    init_box,
    init_cylinder,
)
from fitting._ransac import ransac_primitives
from opifex.geometry import Box, Circle, Cylinder, Rectangle, Sphere, posed


def _circle_points(c, r, n, seed, arc=2 * np.pi):
    t = np.random.default_rng(seed).uniform(0, arc, n)
    return np.asarray(c) + r * np.stack([np.cos(t), np.sin(t)], 1)


def _kasa_numpy(x):
    """Independent truth for noisy data: Kasa's linear least squares (Kasa 1976), NumPy."""
    a = np.column_stack([2 * x, np.ones(len(x))])
    sol, *_ = np.linalg.lstsq(a, np.sum(x * x, 1), rcond=None)
    return sol[:-1], np.sqrt(sol[-1] + sol[:-1] @ sol[:-1])


@settings(max_examples=30, deadline=None)
@given(
    cx=st.floats(-50, 50),
    cy=st.floats(-50, 50),
    r=st.floats(0.05, 20),
    arc=st.floats(0.5, 2 * np.pi),
    seed=st.integers(0, 1000),
)
def test_circle_algebraic_exact_on_noiseless_arcs(cx, cy, r, arc, seed):
    x = _circle_points([cx, cy], r, 40, seed, arc)
    g = fit_circle_algebraic(x)
    scale = max(1.0, abs(cx), abs(cy), r)
    np.testing.assert_allclose(g.center, [cx, cy], atol=1e-12 * scale * 1e2 / arc)
    np.testing.assert_allclose(g.radius, r, atol=1e-12 * scale * 1e2 / arc)


def test_circle_and_sphere_exact_1e12():
    x = _circle_points([0.3, -0.2], 1.2, 200, 0)
    g = fit_circle_algebraic(x)
    assert np.max(np.abs(np.asarray(g.center) - [0.3, -0.2])) < 1e-12
    assert abs(float(g.radius) - 1.2) < 1e-12
    truth = Sphere(center=jnp.array([1.0, -2.0, 0.5]), radius=0.7)
    s = fit_sphere_algebraic(truth.sample_boundary(300, jax.random.PRNGKey(1)))
    assert np.max(np.abs(np.asarray(s.center - truth.center))) < 1e-12
    assert abs(float(s.radius) - 0.7) < 1e-12


def test_circle_algebraic_noisy_close_to_truth_and_kasa():
    rng = np.random.default_rng(3)
    x = _circle_points([0.3, -0.2], 1.2, 5000, 1) + 1e-2 * rng.standard_normal((5000, 2))
    g = fit_circle_algebraic(x)
    c_k, r_k = _kasa_numpy(x)
    # full circle: Taubin and Kasa agree to O(sigma^2), both near the truth to O(sigma/sqrt n)
    assert np.max(np.abs(np.asarray(g.center) - [0.3, -0.2])) < 1e-3
    assert abs(float(g.radius) - 1.2) < 1e-3
    np.testing.assert_allclose(g.center, c_k, atol=1e-4)
    np.testing.assert_allclose(g.radius, r_k, atol=1e-4)


def test_taubin_beats_kasa_on_short_noisy_arc():
    rng = np.random.default_rng(4)
    x = _circle_points([0.0, 0.0], 1.0, 4000, 2, arc=1.0) + 2e-2 * rng.standard_normal((4000, 2))
    _, r_k = _kasa_numpy(x)
    r_t = float(fit_circle_algebraic(x).radius)
    # Kasa's known radius shrinkage on arcs (Chernov 2010, sec. 5.3)
    assert abs(r_t - 1.0) < abs(r_k - 1.0)


def test_weights_mask_points():
    good = _circle_points([1.0, 2.0], 0.5, 50, 5)
    junk = np.random.default_rng(0).uniform(-3, 3, (30, 2))
    w = np.concatenate([np.ones(50), np.zeros(30)])
    g = fit_circle_algebraic(np.concatenate([good, junk]), w)
    np.testing.assert_allclose(g.center, [1.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(g.radius, 0.5, atol=1e-12)


def test_eager_jit_vmap_agree_and_float32():
    xs = np.stack([_circle_points([i, -i], 1 + i, 30, i) for i in range(4)])
    eager = [fit_circle_algebraic(x) for x in xs]
    jitted = jax.jit(fit_circle_algebraic)(xs[2])
    batched = jax.vmap(fit_circle_algebraic)(xs)
    np.testing.assert_allclose(jitted.center, eager[2].center, atol=1e-13)
    np.testing.assert_allclose(batched.radius, [float(g.radius) for g in eager], atol=1e-13)
    g32 = fit_circle_algebraic(xs[1].astype(np.float32))
    assert g32.center.dtype == jnp.float32 and g32.radius.dtype == jnp.float32
    np.testing.assert_allclose(g32.radius, 2.0, atol=1e-5)


def test_algebraic_gradient_matches_finite_differences():
    x0 = _circle_points([0.3, -0.2], 1.2, 20, 7) + 1e-2 * np.random.default_rng(1).normal(
        size=(20, 2)
    )

    def f(x):
        return fit_circle_algebraic(x).radius

    g = np.asarray(jax.grad(f)(jnp.asarray(x0)))
    h = 1e-6
    fd = np.zeros_like(x0)
    for i in range(3):
        for j in range(2):
            e = np.zeros_like(x0)
            e[i, j] = h
            fd[i, j] = (float(f(x0 + e)) - float(f(x0 - e))) / (2 * h)
    np.testing.assert_allclose(g[:3], fd[:3], atol=1e-7)


def test_init_box_recovers_rotated_rectangle():
    truth = posed(Rectangle(center=jnp.zeros(2), width=2.0, height=1.0), 0.4, jnp.array([0.5, 0.1]))
    b = init_box(truth.sample_boundary(4000, jax.random.PRNGKey(2)))
    np.testing.assert_allclose(b.translation, [0.5, 0.1], atol=2e-2)
    np.testing.assert_allclose(b.shape.width, 2.0, atol=1e-2)
    np.testing.assert_allclose(b.shape.height, 1.0, atol=1e-2)
    angle = float(np.arctan2(b.rotation[1, 0], b.rotation[0, 0]))
    # a rectangle is symmetric under a half turn: the angle is defined modulo pi
    assert abs((angle - 0.4 + np.pi / 2) % np.pi - np.pi / 2) < 2e-2
    assert abs(np.linalg.det(np.asarray(b.rotation)) - 1) < 1e-12
    # as a geometry it nearly reproduces the truth's SDF
    probe = jax.random.uniform(jax.random.PRNGKey(3), (500, 2), minval=-2, maxval=2)
    assert float(jnp.max(jnp.abs(b.distance(probe) - truth.distance(probe)))) < 3e-2


def test_init_box_3d_and_jit():
    truth = posed(
        Box(center=jnp.zeros(3), size=jnp.array([3.0, 2.0, 1.0])), jnp.array([0.3, -0.2, 0.5])
    )
    pts = truth.sample_boundary(6000, jax.random.PRNGKey(4))
    b = init_box(pts)
    # PCA axes carry O(1/sqrt(n)) sampling error, which widens the extents: a guess, not a fit
    np.testing.assert_allclose(jnp.sort(b.shape.size)[::-1], [3.0, 2.0, 1.0], atol=6e-2)
    rel = np.abs(np.asarray(b.rotation).T @ np.asarray(truth.rotation))
    np.testing.assert_allclose(np.sort(rel, axis=1)[:, -1], 1.0, atol=1e-3)
    bj = jax.jit(init_box)(pts)
    np.testing.assert_allclose(bj.shape.size, b.shape.size, atol=1e-12)


@pytest.mark.parametrize(("radius", "height"), [(0.5, 3.0), (2.0, 0.5)])
def test_init_cylinder_tall_and_squat(radius, height):
    axis = np.array([1.0, 1.0, 0.3]) / np.linalg.norm([1.0, 1.0, 0.3])
    truth = Cylinder(center=jnp.array([0.1, 0.2, 0.3]), radius=radius, height=height, axis=axis)
    g = init_cylinder(truth.sample_boundary(6000, jax.random.PRNGKey(5)))
    assert abs(abs(float(jnp.dot(g.unit_axis, axis))) - 1) < 1e-4
    np.testing.assert_allclose(g.center, [0.1, 0.2, 0.3], atol=3e-2)
    np.testing.assert_allclose(g.radius, radius, atol=4e-2 * radius)
    np.testing.assert_allclose(g.height, height, atol=5e-2 * height)
    # the wrong principal axis (swap tall/squat) would be off by far more than that
    assert abs(float(g.height) - float(g.radius)) > 0.5 * abs(height - radius)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match=r"points must have shape \(n, 2\)"):
        fit_circle_algebraic(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="at least 4 points"):
        fit_sphere_algebraic(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="weights must have shape"):
        fit_circle_algebraic(np.zeros((5, 2)), np.ones(4))
    with pytest.raises(ValueError, match="points must have shape"):
        init_box(np.zeros((5, 4)))
    x = np.zeros((10, 2))
    with pytest.raises(ValueError, match="kind 'sphere' needs 3D"):
        ransac_primitives(x, jax.random.PRNGKey(0), kinds=("sphere",), threshold=0.1)
    with pytest.raises(ValueError, match="kinds must contain"):
        ransac_primitives(x, jax.random.PRNGKey(0), kinds=("plane",), threshold=0.1)
    with pytest.raises(ValueError, match="threshold must be a positive"):
        ransac_primitives(x, jax.random.PRNGKey(0), threshold=-1.0)
    with pytest.raises(ValueError, match="n_primitives must be a positive int"):
        ransac_primitives(x, jax.random.PRNGKey(0), threshold=0.1, n_primitives=0)
    with pytest.raises(ValueError, match="NaN"):
        ransac_primitives(np.full((10, 2), np.nan), jax.random.PRNGKey(0), threshold=0.1)


def test_ransac_three_circles_with_outliers():
    truths = [([-1.0, 0.0], 0.8), ([1.2, 0.5], 0.6), ([0.2, -1.3], 0.5)]
    rng = np.random.default_rng(0)
    clean = np.concatenate(
        [_circle_points(c, r, 800, i) for i, (c, r) in enumerate(truths)]
    ) + 2e-3 * rng.standard_normal((2400, 2))
    outliers = rng.uniform(-2.5, 2.5, (600, 2))  # 20 % of the cloud
    cloud = np.concatenate([clean, outliers])
    res = ransac_primitives(cloud, jax.random.PRNGKey(0), n_primitives=3, threshold=1e-2)
    assert len(res.geometries) == 3
    found = [(np.asarray(g.center), float(g.radius)) for g in res.geometries]
    for c, r in truths:
        fc, fr = min(found, key=lambda v: np.linalg.norm(v[0] - c))
        assert np.linalg.norm(fc - c) < 1e-2
        assert abs(fr - r) < 1e-2
    # masks are disjoint, and each holds (almost) its circle's points and few outliers
    m = np.asarray(res.inlier_masks)
    assert m.sum(0).max() == 1
    assert 0.95 * 2400 < m[:, :2400].sum() <= 2400
    assert m[:, 2400:].sum() < 0.05 * 600
    assert all(f.success for f in res.fits)


def test_ransac_sphere_20pct_outliers_1e4():
    truth = Sphere(center=jnp.array([0.3, -0.2, 0.1]), radius=1.0)
    q = truth.sample_boundary(8000, jax.random.PRNGKey(1))
    q = q + 1e-3 * jax.random.normal(jax.random.PRNGKey(2), q.shape)
    cloud = jnp.concatenate(
        [q, jax.random.uniform(jax.random.PRNGKey(3), (2000, 3), minval=-1.5, maxval=1.5)]
    )
    res = ransac_primitives(cloud, jax.random.PRNGKey(0), kinds=("sphere",), threshold=5e-3)
    g = res.geometries[0]
    assert isinstance(g, Sphere)
    assert float(jnp.linalg.norm(g.center - truth.center)) < 1e-3
    assert abs(float(g.radius) - 1.0) < 1e-3
    # without refinement the result is the LO-RANSAC algebraic refit: close, but this test
    # pins that refinement is what runs (the fit result is attached)
    assert res.fits[0] is not None and res.fits[0].steps >= 1
    raw = ransac_primitives(
        cloud, jax.random.PRNGKey(0), kinds=("sphere",), threshold=5e-3, refine=False
    )
    assert raw.fits == (None,)
    assert float(jnp.linalg.norm(raw.geometries[0].center - truth.center)) < 1e-2


def test_ransac_stops_when_nothing_left():
    x = _circle_points([0.0, 0.0], 1.0, 300, 1)
    res = ransac_primitives(x, jax.random.PRNGKey(1), n_primitives=3, threshold=1e-3, refine=False)
    assert len(res.geometries) == 1
    assert res.inlier_counts == (300,)
    assert not bool(jnp.any(res.unassigned))
    np.testing.assert_allclose(res.geometries[0].radius, 1.0, atol=1e-10)


def test_ransac_deterministic_in_key():
    x = _circle_points([0.0, 0.0], 1.0, 300, 1)
    x = np.concatenate([x, np.random.default_rng(0).uniform(-1, 1, (100, 2))])
    a = ransac_primitives(x, jax.random.PRNGKey(3), threshold=1e-3, refine=False)
    b = ransac_primitives(x, jax.random.PRNGKey(3), threshold=1e-3, refine=False)
    assert np.array_equal(np.asarray(a.inlier_masks), np.asarray(b.inlier_masks))
    assert isinstance(a.geometries[0], Circle)
