"""Axis-aligned ellipses with the exact signed distance (rotate them with `posed`)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractPrimitive
from .._numerics import bisect_increasing, bisection_steps, safe_norm, vdot
from .._validation import check_shape, finite, positive

_TABLE_SIZE = 4097  # arc-length table for uniform boundary sampling


def ellipse_perimeter(a: Array, b: Array, steps: int = 12) -> Array:
    """Exact perimeter 4 a E(1 - b^2/a^2) by the arithmetic-geometric mean.

    P = 2 pi / M(a, b) * ((a^2 + b^2)/2 - sum_{n>=1} 2^(n-1) c_n^2), c_n = (a_{n-1} - b_{n-1})/2
    (Gauss-Legendre; see e.g. Abramowitz & Stegun 17.6).  Twelve steps reach double precision
    for any aspect ratio below 1e12 since the AGM converges quadratically.
    """
    x, y = a, b
    total = 0.5 * (a * a + b * b)
    weight = 1.0
    for _ in range(steps):
        c = 0.5 * (x - y)
        x, y = 0.5 * (x + y), jnp.sqrt(x * y)
        total = total - weight * c * c
        weight = 2 * weight
    return 2 * jnp.pi * total / x


class Ellipse(AbstractPrimitive):
    """Ellipse (x/a)^2 + (y/b)^2 <= 1 about `center` with `semi_axes = (a, b)`.

    The exact distance is the distance to the closest boundary point.  That point's angle is
    the unique root in the first quadrant of the normal equation (Eberly, "Distance from a
    point to an ellipse", 2013), found by fixed-step bisection; gradients come from the
    envelope theorem (the distance is evaluated at the stopped-gradient angle), so they are
    exact too.
    """

    center: Float[Array, "2"] = eqx.field(converter=finite("center"))
    semi_axes: Float[Array, "2"] = eqx.field(converter=positive("semi_axes"))

    def __check_init__(self):
        check_shape(self.center, (2,), "Ellipse center")
        check_shape(self.semi_axes, (2,), "Ellipse semi_axes")

    @property
    def dim(self) -> int:
        return 2

    @property
    def bounds(self) -> Float[Array, "2 2"]:
        return jnp.stack([self.center - self.semi_axes, self.center + self.semi_axes], -1)

    @property
    def measure(self) -> Float[Array, ""]:
        return jnp.pi * self.semi_axes[0] * self.semi_axes[1]

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        return ellipse_perimeter(jnp.max(self.semi_axes), jnp.min(self.semi_axes))

    def _sdf(self, x):
        a, b = self.semi_axes[0], self.semi_axes[1]
        y = jnp.abs(x - self.center)
        sa, sb, sy = jax.lax.stop_gradient((a, b, y))

        def normal_equation(t):  # d/dt of half the squared distance, increasing at the root
            return (
                (sb * sb - sa * sa) * jnp.sin(t) * jnp.cos(t)
                + sa * sy[0] * jnp.sin(t)
                - (sb * sy[1] * jnp.cos(t))
            )

        zero = jnp.zeros((), y.dtype)
        t = bisect_increasing(normal_equation, zero, zero + jnp.pi / 2, bisection_steps(y.dtype))
        closest = jnp.stack([a * jnp.cos(t), b * jnp.sin(t)])
        # At the root y - closest is parallel to the outward normal, so projecting on the
        # normal gives the signed distance with a sign that is smooth across the boundary
        # (a separate inside test could disagree with the direction at round-off level).
        normal = jnp.stack([b * jnp.cos(t), a * jnp.sin(t)])
        return vdot(y - closest, normal / safe_norm(normal))

    def _arc_table(self):
        a, b = self.semi_axes[0], self.semi_axes[1]
        theta = jnp.linspace(0.0, 2 * jnp.pi, _TABLE_SIZE, dtype=self.center.dtype)
        speed = jnp.sqrt((a * jnp.sin(theta)) ** 2 + (b * jnp.cos(theta)) ** 2)
        steps = 0.5 * (speed[1:] + speed[:-1]) * (theta[1] - theta[0])
        return theta, jnp.concatenate([jnp.zeros(1, steps.dtype), jnp.cumsum(steps)])

    def _boundary_point(self, key: PRNGKeyArray):
        # Inverse arc-length CDF from a trapezoid table (4096 cells): the density error is
        # second order in the cell width, far below what any sample can resolve.
        a, b = self.semi_axes[0], self.semi_axes[1]
        theta, arc = self._arc_table()
        s = jax.random.uniform(key, (), self.center.dtype) * arc[-1]
        t = jnp.interp(s, arc, theta)
        point = self.center + jnp.stack([a * jnp.cos(t), b * jnp.sin(t)])
        normal = jnp.stack([b * jnp.cos(t), a * jnp.sin(t)])
        return point, normal / safe_norm(normal), self.boundary_measure

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        k_r, k_t = jax.random.split(key)
        rho = jnp.sqrt(jax.random.uniform(k_r, (n, 1), self.center.dtype))
        t = jax.random.uniform(k_t, (n,), self.center.dtype, 0.0, 2 * jnp.pi)
        disk = rho * jnp.stack([jnp.cos(t), jnp.sin(t)], -1)
        return self.center[None, :] + disk * self.semi_axes[None, :]
