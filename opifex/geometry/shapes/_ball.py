"""Balls: `Circle` (2D) and `Sphere` (3D) share one dimension-generic implementation."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractPrimitive
from .._numerics import safe_norm, safe_normalize
from .._validation import check_shape, finite, positive


def unit_ball_volume(d: int) -> float:
    """Volume of the unit ball in R^d: pi^(d/2) / Gamma(d/2 + 1)."""
    return math.pi ** (d / 2) / math.gamma(d / 2 + 1)


class AbstractBall(AbstractPrimitive):
    """The closed ball |x - center| <= radius; exact SDF |x - center| - radius."""

    center: eqx.AbstractVar[Float[Array, " dim"]]
    radius: eqx.AbstractVar[Float[Array, ""]]

    @property
    def dim(self) -> int:
        return self.center.shape[-1]

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        return jnp.stack([self.center - self.radius, self.center + self.radius], axis=-1)

    @property
    def measure(self) -> Float[Array, ""]:
        return unit_ball_volume(self.dim) * self.radius**self.dim

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        # d/dr of the volume: d * V_d * r^(d-1)
        return self.dim * unit_ball_volume(self.dim) * self.radius ** (self.dim - 1)

    def _sdf(self, x):
        return safe_norm(x - self.center) - self.radius

    def _boundary_point(self, key: PRNGKeyArray):
        # An isotropic Gaussian direction is uniform on the sphere (Muller 1959).
        n = safe_normalize(jax.random.normal(key, (self.dim,), self.center.dtype))
        return self.center + self.radius * n, n, self.boundary_measure

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        k_dir, k_rad = jax.random.split(key)
        dirs = safe_normalize(jax.random.normal(k_dir, (n, self.dim), self.center.dtype))
        # radius density proportional to rho^(d-1): inverse CDF u^(1/d)
        rho = jax.random.uniform(k_rad, (n, 1), self.center.dtype) ** (1.0 / self.dim)
        return self.center[None, :] + self.radius * rho * dirs


class Circle(AbstractBall):
    """Disk of radius `radius` about `center` (shape `(2,)`).

    Example: `Circle(center=jnp.array([1.0, 0.5]), radius=0.8)`.
    """

    center: Float[Array, "2"] = eqx.field(converter=finite("center"))
    radius: Float[Array, ""] = eqx.field(converter=positive("radius"))

    def __check_init__(self):
        check_shape(self.center, (2,), "Circle center")
        check_shape(self.radius, (), "Circle radius")


class Sphere(AbstractBall):
    """Solid ball of radius `radius` about `center` (shape `(3,)`)."""

    center: Float[Array, "3"] = eqx.field(converter=finite("center"))
    radius: Float[Array, ""] = eqx.field(converter=positive("radius"))

    def __check_init__(self):
        check_shape(self.center, (3,), "Sphere center")
        check_shape(self.radius, (), "Sphere radius")
