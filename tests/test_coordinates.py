"""Coordinate conversions and homogeneous transforms: closed-form values, round trips,
finite gradients at the origin and the poles, agreement with the SE(2)/SE(3) groups."""

from __future__ import annotations

import hypothesis.extra.numpy as hnp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from opifex.geometry import coordinates as C
from opifex.geometry.algebra import SE2Group, SE3Group, SO3Group

finite = st.floats(-10.0, 10.0, allow_nan=False)


def test_known_values():
    pts = jnp.asarray([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -2.0], [0.0, 0.0]])
    np.testing.assert_allclose(
        C.cartesian_to_polar(pts),
        [[1, 0], [1, np.pi / 2], [1, np.pi], [2, -np.pi / 2], [0, 0]],
        atol=1e-15,
    )
    sph = C.cartesian_to_spherical(
        jnp.asarray([[0.0, 0.0, 2.0], [0.0, 0.0, -1.0], [1.0, 1.0, 0.0]])
    )
    np.testing.assert_allclose(
        sph, [[2, 0, 0], [1, np.pi, 0], [np.sqrt(2), np.pi / 2, np.pi / 4]], atol=1e-15
    )
    cyl = C.cartesian_to_cylindrical(jnp.asarray([3.0, 4.0, -1.0]))
    np.testing.assert_allclose(cyl, [5.0, np.arctan2(4, 3), -1.0], atol=1e-15)


def test_polar_angle_is_accurate_near_the_pole():
    """arccos(z / r) returns 0 for polar angles below ~1e-8; atan2(rho, z) keeps them."""
    for theta in [1e-5, 1e-9, 1e-14]:
        p = jnp.asarray([np.sin(theta), 0.0, np.cos(theta)])
        np.testing.assert_allclose(C.cartesian_to_spherical(p)[1], theta, rtol=1e-12)


@settings(max_examples=30, deadline=None)
@given(
    p2=hnp.arrays(np.float64, (4, 2), elements=finite),
    p3=hnp.arrays(np.float64, (4, 3), elements=finite),
)
def test_round_trips(p2, p3):
    np.testing.assert_allclose(C.polar_to_cartesian(C.cartesian_to_polar(p2)), p2, atol=1e-12)
    np.testing.assert_allclose(
        C.cylindrical_to_cartesian(C.cartesian_to_cylindrical(p3)), p3, atol=1e-12
    )
    np.testing.assert_allclose(
        C.spherical_to_cartesian(C.cartesian_to_spherical(p3)), p3, atol=1e-12
    )
    # the radii are norms, the angles in their documented ranges
    sph = np.asarray(C.cartesian_to_spherical(p3))
    np.testing.assert_allclose(sph[:, 0], np.linalg.norm(p3, axis=1), atol=1e-12)
    assert np.all((sph[:, 1] >= 0) & (sph[:, 1] <= np.pi))
    assert np.all((sph[:, 2] > -np.pi - 1e-15) & (sph[:, 2] <= np.pi))


@pytest.mark.parametrize(
    "fn, point",
    [
        (C.cartesian_to_polar, [0.0, 0.0]),
        (C.cartesian_to_cylindrical, [0.0, 0.0, 1.0]),
        (C.cartesian_to_spherical, [0.0, 0.0, 0.0]),  # origin
        (C.cartesian_to_spherical, [0.0, 0.0, 2.0]),  # north pole
        (C.cartesian_to_spherical, [0.0, 0.0, -2.0]),  # south pole
    ],
)
def test_gradients_are_finite_at_singular_points(fn, point):
    p = jnp.asarray(point)
    for jac in (jax.jacfwd, jax.jacrev):
        assert np.all(np.isfinite(jac(fn)(p)))
    assert np.all(np.isfinite(jax.grad(lambda q: jnp.sum(fn(q) ** 2))(p)))


@pytest.mark.parametrize(
    "fn, point",
    [
        (C.cartesian_to_polar, [0.3, -1.2]),
        (C.polar_to_cartesian, [1.5, 2.0]),
        (C.cartesian_to_cylindrical, [0.3, -1.2, 0.7]),
        (C.cylindrical_to_cartesian, [1.5, 2.0, -0.3]),
        (C.cartesian_to_spherical, [0.3, -1.2, 0.7]),
        (C.spherical_to_cartesian, [1.5, 2.0, -0.3]),
    ],
)
def test_jacobians_match_finite_differences(fn, point):
    p = jnp.asarray(point)
    h = 1e-6
    fd = np.stack([(fn(p + h * e) - fn(p - h * e)) / (2 * h) for e in np.eye(len(point))], -1)
    np.testing.assert_allclose(jax.jacfwd(fn)(p), fd, atol=1e-8)
    np.testing.assert_allclose(jax.jacrev(fn)(p), jax.jacfwd(fn)(p), atol=1e-14)


def test_spherical_jacobian_determinant_is_the_volume_element():
    """|d(x,y,z)/d(r,theta,phi)| = r^2 sin(theta): a check of the whole convention."""
    q = jnp.asarray([1.7, 0.6, -2.2])
    det = jnp.linalg.det(jax.jacfwd(C.spherical_to_cartesian)(q))
    np.testing.assert_allclose(det, 1.7**2 * np.sin(0.6), rtol=1e-13)


def test_homogeneous_transforms_match_the_groups():
    t2 = jnp.asarray([0.5, -1.0])
    m2 = C.homogeneous_transform_2d(translation=t2, angle=0.7)
    r2 = jnp.asarray([[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]])
    np.testing.assert_allclose(m2, SE2Group().from_rotation_translation(r2, t2), atol=1e-15)
    w = jnp.asarray([0.2, -0.4, 1.1])
    t3 = jnp.asarray([1.0, 2.0, 3.0])
    m3 = C.homogeneous_transform_3d(translation=t3, rotation=w)
    np.testing.assert_allclose(
        m3, SE3Group().from_rotation_translation(SO3Group().exp(w), t3), atol=1e-15
    )
    np.testing.assert_allclose(
        C.homogeneous_transform_3d(rotation=SO3Group().exp(w)),
        SE3Group().exp(jnp.concatenate([jnp.zeros(3), w])),
        atol=1e-15,
    )
    pts = jnp.asarray(np.random.default_rng(0).normal(size=(5, 3)))
    np.testing.assert_allclose(
        C.apply_homogeneous(m3, pts), SE3Group().apply_transformation(m3, pts), atol=1e-14
    )


def test_scale_is_applied_before_rotation():
    m = C.homogeneous_transform_2d(translation=[1.0, 0.0], angle=np.pi / 2, scale=[2.0, 3.0])
    # (1, 1) -> scale (2, 3) -> rotate by 90 degrees (-3, 2) -> translate (-2, 2)
    np.testing.assert_allclose(
        C.apply_homogeneous(m, jnp.asarray([1.0, 1.0])), [-2.0, 2.0], atol=1e-15
    )
    m3 = C.homogeneous_transform_3d(scale=2.0)
    np.testing.assert_allclose(m3, np.diag([2.0, 2.0, 2.0, 1.0]))


def test_apply_homogeneous_batches_and_divides_by_w():
    ms = jnp.stack(
        [C.homogeneous_transform_2d(angle=a, translation=[a, 0.0]) for a in (0.1, 0.2, 0.3)]
    )
    pts = jnp.asarray(np.random.default_rng(1).normal(size=(3, 2)))
    one_each = C.apply_homogeneous(ms, pts)
    for i in range(3):
        np.testing.assert_allclose(one_each[i], C.apply_homogeneous(ms[i], pts[i]), atol=1e-15)
    # a projective matrix: w = 2 everywhere halves the point
    proj = jnp.diag(jnp.asarray([1.0, 1.0, 2.0]))
    np.testing.assert_allclose(C.apply_homogeneous(proj, pts), pts / 2, atol=1e-15)


def test_transform_builders_are_differentiable():
    def loss(params):
        t, a, s = params
        m = C.homogeneous_transform_2d(translation=t, angle=a, scale=s)
        return jnp.sum(C.apply_homogeneous(m, jnp.asarray([[1.0, 2.0], [-1.0, 0.5]])) ** 2)

    params = (jnp.asarray([0.1, 0.2]), jnp.asarray(0.3), jnp.asarray([1.5, 0.7]))
    g = jax.grad(loss)(params)
    h = 1e-6
    for i in range(3):
        leaf = np.asarray(params[i], float)
        for j in np.ndindex(leaf.shape):
            e = np.zeros_like(leaf)
            e[j] = h
            plus = list(params)
            minus = list(params)
            plus[i], minus[i] = jnp.asarray(leaf + e), jnp.asarray(leaf - e)
            fd = (loss(tuple(plus)) - loss(tuple(minus))) / (2 * h)
            np.testing.assert_allclose(np.asarray(g[i])[j], fd, rtol=1e-7)


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match=r"points must have shape \(\.\.\., 2\)"):
        C.cartesian_to_polar(jnp.zeros(3))
    with pytest.raises(ValueError, match=r"coords must have shape \(\.\.\., 3\)"):
        C.spherical_to_cartesian(jnp.zeros((4, 2)))
    with pytest.raises(ValueError, match="rotation must be a"):
        C.homogeneous_transform_3d(rotation=jnp.zeros(4))
    with pytest.raises(ValueError, match="transform must have shape"):
        C.apply_homogeneous(jnp.eye(4), jnp.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"scale must be a scalar or have shape \(2,\)"):
        C.homogeneous_transform_2d(scale=[1.0, 2.0, 3.0])


def test_dtype_and_jit():
    p = jnp.asarray([[0.3, 0.4, 1.2]], jnp.float32)
    assert C.cartesian_to_spherical(p).dtype == jnp.float32
    np.testing.assert_allclose(
        jax.jit(C.cartesian_to_spherical)(p), C.cartesian_to_spherical(p), atol=1e-7
    )
