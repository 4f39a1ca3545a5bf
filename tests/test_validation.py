"""Bad input: ValueError naming the argument at construction; runtime errors under jit."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import pytest

from opifex.geometry import (
    Box,
    Capsule,
    Circle,
    Cylinder,
    Ellipse,
    Polygon,
    Rectangle,
    Sphere,
    Torus,
    posed,
    scaled,
    smooth_union,
    union,
)

# How an eqx.error_if failure reaches the caller depends on the entry point: EquinoxRuntimeError
# under filter_jit, a JaxRuntimeError (or ValueError) wrapping it from the callback under jax.jit.
RUNTIME_ERRORS = (eqx.EquinoxRuntimeError, jax.errors.JaxRuntimeError, ValueError)


@pytest.mark.parametrize(
    "build,match",
    [
        (lambda: Circle(jnp.zeros(3), 1.0), r"Circle center must have shape \(2,\)"),
        (lambda: Circle(jnp.zeros(2), -1.0), "radius must be positive"),
        (lambda: Circle(jnp.zeros(2), 0.0), "radius must be positive"),
        (lambda: Circle(jnp.zeros(2), jnp.ones(2)), r"Circle radius must have shape \(\)"),
        (lambda: Sphere(jnp.zeros(2), 1.0), r"Sphere center must have shape \(3,\)"),
        (lambda: Rectangle(jnp.zeros(2), -2.0, 1.0), "width must be positive"),
        (lambda: Rectangle(jnp.zeros(2), 2.0, 0), "height must be positive"),
        (lambda: Box(jnp.zeros(3), jnp.array([1.0, -1.0, 1.0])), "size must be positive"),
        (lambda: Box(jnp.zeros(3), jnp.ones(2)), r"Box size must have shape \(3,\)"),
        (lambda: Polygon(jnp.zeros((2, 2))), r"shape \(n, 2\) with n >= 3"),
        (lambda: Polygon(jnp.zeros((4, 3))), r"shape \(n, 2\) with n >= 3"),
        (lambda: Polygon(jnp.array([[0.0, 0], [1, 1], [1, 0], [0, 1]])), "simple polygon"),
        (lambda: Polygon(jnp.array([[0.0, 0], [1, 0], [1, 0], [0, 1]])), "zero-length edge"),
        (lambda: Ellipse(jnp.zeros(2), jnp.array([1.0, 0.0])), "semi_axes must be positive"),
        (lambda: Cylinder(jnp.zeros(3), 1.0, 1.0, jnp.zeros(3)), "axis must be a non-zero"),
        (lambda: Torus(jnp.zeros(3), 0.5, 1.0), "major_radius must exceed minor_radius"),
        (lambda: Capsule(jnp.zeros(3), jnp.zeros(2), 1.0), r"Capsule end must have shape"),
        (lambda: posed(Circle(jnp.zeros(2), 1.0), jnp.ones((2, 2))), "proper rotation"),
        (
            lambda: posed(Circle(jnp.zeros(2), 1.0), jnp.diag(jnp.array([1.0, -1.0]))),
            "proper rotation",
        ),
        (lambda: scaled(Circle(jnp.zeros(2), 1.0), -2.0), "factor must be positive"),
        (lambda: union(Circle(jnp.zeros(2), 1.0), Sphere(jnp.zeros(3), 1.0)), "same dimension"),
        (lambda: union(Circle(jnp.zeros(2), 1.0), "disk"), "must be an opifex geometry"),
        (
            lambda: smooth_union(Circle(jnp.zeros(2), 1.0), Circle(jnp.ones(2), 1.0), -0.1),
            "k must be non-negative",
        ),
    ],
)
def test_bad_construction_raises_value_error(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_bad_points_and_sizes():
    c = Circle(jnp.zeros(2), 1.0)
    with pytest.raises(ValueError, match=r"points must have shape \(\.\.\., 2\)"):
        c.distance(jnp.zeros(3))
    with pytest.raises(ValueError, match=r"points must have shape"):
        c.contains(jnp.zeros((4, 3)))
    for bad in (0, -5, 2.5, True):
        with pytest.raises(ValueError, match="n_points must be a positive int"):
            c.sample_boundary(bad, jax.random.PRNGKey(0))


def test_invalid_traced_value_fails_at_run_time():
    @jax.jit
    def f(r):
        return Circle(jnp.zeros(2), r).distance(jnp.ones(2))

    assert float(f(1.0)) == pytest.approx(2**0.5 - 1)
    with pytest.raises(RUNTIME_ERRORS, match="radius must be positive"):
        jax.block_until_ready(f(-1.0))


def test_integer_parameters_become_floats():
    c = Circle(jnp.array([0, 0]), 1)
    assert jnp.issubdtype(c.center.dtype, jnp.floating)
    assert jnp.issubdtype(c.radius.dtype, jnp.floating)
    assert float(c.distance(jnp.array([3, 0]))) == 2.0


@pytest.mark.parametrize(
    "build,match",
    [
        (lambda v: Torus(jnp.zeros(3), v, 1.0), "major_radius must exceed minor_radius"),
        (lambda v: Cylinder(jnp.zeros(3), 1.0, 1.0, v * jnp.zeros(3)), "axis must be a non-zero"),
        (lambda v: Torus(jnp.zeros(3), 2.0, 1.0, v * jnp.zeros(3)), "axis must be a non-zero"),
        (lambda v: posed(Circle(jnp.zeros(2), 1.0), v * jnp.eye(2)), "proper rotation"),
        (
            lambda v: posed(Circle(jnp.zeros(2), 1.0), jnp.diag(jnp.stack([v, -v]))),
            "proper rotation",
        ),
    ],
)
def test_invalid_traced_construction_fails_at_run_time(build, match):
    @jax.jit
    def f(v):
        return build(v).distance(jnp.ones(build(v).dim) * 3.0)

    with pytest.raises(RUNTIME_ERRORS, match=match):
        jax.block_until_ready(f(0.5 if "minor" in match else 2.0 if "rotation" in match else 1.0))


def test_valid_traced_construction_runs():
    @jax.jit
    def f(big, angle):
        torus = Torus(jnp.zeros(3), big, 0.5)
        disk = posed(Circle(jnp.zeros(2), 1.0), angle, jnp.zeros(2))
        return torus.distance(jnp.zeros(3)), disk.distance(jnp.array([2.0, 0.0]))

    d_torus, d_disk = f(2.0, 0.3)
    assert float(d_torus) == pytest.approx(1.5) and float(d_disk) == pytest.approx(1.0)
