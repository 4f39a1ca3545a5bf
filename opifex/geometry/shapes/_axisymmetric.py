"""Solids of revolution about an arbitrary axis: `Cylinder` (finite, capped) and `Torus`.

Both are written in the local coordinates (axial h, radial rho) about a unit axis u through
the centre; the axis is a leaf (normalised inside the kernels), so it can be fitted.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractPrimitive, piece_choice
from .._numerics import (
    bisect_increasing,
    bisection_steps,
    orthonormal_frame,
    safe_norm,
    safe_normalize,
    vdot,
)
from .._validation import check_shape, finite, is_traced, nonzero_vector, positive
from ..sampling import bounding_box_interior
from ._box import box_sdf


def _unit_axis(axis):
    return safe_normalize(axis, fallback=jnp.array([0.0, 0.0, 1.0], axis.dtype))


def _axial_radial(x, center, u):
    rel = x - center
    h = vdot(rel, u)
    return h, safe_norm(rel - h * u)


def _check_axis(axis, owner: str) -> None:
    check_shape(axis, (3,), f"{owner} axis")  # non-zero is checked by the converter


def _default_axis():
    return jnp.array([0.0, 0.0, 1.0])


class Cylinder(AbstractPrimitive):
    """Finite capped cylinder: radius `radius`, length `height` along `axis`, centred at `center`.

    SDF: the exact 2D box distance in (rho - radius, |h| - height/2) (Quilez, capped cylinder).
    """

    center: Float[Array, "3"] = eqx.field(converter=finite("center"))
    radius: Float[Array, ""] = eqx.field(converter=positive("radius"))
    height: Float[Array, ""] = eqx.field(converter=positive("height"))
    axis: Float[Array, "3"] = eqx.field(
        converter=nonzero_vector("axis"), default_factory=_default_axis
    )

    def __check_init__(self):
        check_shape(self.center, (3,), "Cylinder center")
        check_shape(self.radius, (), "Cylinder radius")
        check_shape(self.height, (), "Cylinder height")
        _check_axis(self.axis, "Cylinder")

    @property
    def dim(self) -> int:
        return 3

    @property
    def unit_axis(self) -> Float[Array, "3"]:
        return _unit_axis(self.axis)

    @property
    def bounds(self) -> Float[Array, "3 2"]:
        u = self.unit_axis
        ext = jnp.abs(u) * self.height / 2 + self.radius * jnp.sqrt(jnp.clip(1 - u * u, 0.0))
        return jnp.stack([self.center - ext, self.center + ext], -1)

    @property
    def measure(self) -> Float[Array, ""]:
        return jnp.pi * self.radius**2 * self.height

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        return 2 * jnp.pi * self.radius * (self.height + self.radius)

    def _sdf(self, x):
        h, rho = _axial_radial(x, self.center, self.unit_axis)
        return box_sdf(jnp.stack([rho - self.radius, jnp.abs(h) - self.height / 2]))

    def _boundary_point(self, key: PRNGKeyArray):
        dtype = self.center.dtype
        u = self.unit_axis
        e1, e2 = orthonormal_frame(u)
        sel, v, w = jax.random.uniform(key, (3,), dtype)
        lateral = 2 * jnp.pi * self.radius * self.height
        cap = jnp.pi * self.radius**2
        piece, weight = piece_choice(sel, jnp.stack([lateral, cap, cap]))
        phi = 2 * jnp.pi * w
        radial = jnp.cos(phi) * e1 + jnp.sin(phi) * e2
        on_side = piece == 0
        top = piece == 2
        cap_sign = jnp.where(top, 1.0, -1.0).astype(dtype)
        side_point = (v - 0.5) * self.height * u + self.radius * radial
        cap_point = cap_sign * self.height / 2 * u + self.radius * jnp.sqrt(v) * radial
        point = self.center + jnp.where(on_side, side_point, cap_point)
        return point, jnp.where(on_side, radial, cap_sign * u), weight

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        dtype = self.center.dtype
        u = self.unit_axis
        e1, e2 = orthonormal_frame(u)
        v, w, z = jax.random.uniform(key, (3, n, 1), dtype)
        phi = 2 * jnp.pi * w
        rho = self.radius * jnp.sqrt(v)
        radial = jnp.cos(phi) * e1[None, :] + jnp.sin(phi) * e2[None, :]
        return self.center[None, :] + (z - 0.5) * self.height * u[None, :] + rho * radial


class Torus(AbstractPrimitive):
    """Ring torus: tube of radius `minor_radius` around a circle of radius `major_radius`
    about `axis` through `center` (requires major_radius > minor_radius).

    SDF: |(rho - R, h)| - r, exact for a ring torus.
    """

    center: Float[Array, "3"]
    major_radius: Float[Array, ""]
    minor_radius: Float[Array, ""]
    axis: Float[Array, "3"]

    def __init__(self, center, major_radius, minor_radius, axis=None):
        self.center = finite("center")(center)
        big = positive("major_radius")(major_radius)
        small = positive("minor_radius")(minor_radius)
        if is_traced(big) or is_traced(small):
            # the concrete case gets a ValueError with the values in __check_init__
            small = eqx.error_if(
                small, ~(big > small), "Torus major_radius must exceed minor_radius (a ring torus)"
            )
        self.major_radius, self.minor_radius = big, small
        self.axis = nonzero_vector("axis")(_default_axis() if axis is None else axis)

    def __check_init__(self):
        check_shape(self.center, (3,), "Torus center")
        check_shape(self.major_radius, (), "Torus major_radius")
        check_shape(self.minor_radius, (), "Torus minor_radius")
        _check_axis(self.axis, "Torus")
        if not (is_traced(self.major_radius) or is_traced(self.minor_radius)) and not (
            float(self.major_radius) > float(self.minor_radius)
        ):
            raise ValueError(
                "Torus major_radius must exceed minor_radius (a ring torus), got "
                f"{float(self.major_radius)} <= {float(self.minor_radius)}"
            )

    @property
    def dim(self) -> int:
        return 3

    @property
    def unit_axis(self) -> Float[Array, "3"]:
        return _unit_axis(self.axis)

    @property
    def bounds(self) -> Float[Array, "3 2"]:
        u = self.unit_axis
        ext = self.major_radius * jnp.sqrt(jnp.clip(1 - u * u, 0.0)) + self.minor_radius
        return jnp.stack([self.center - ext, self.center + ext], -1)

    @property
    def measure(self) -> Float[Array, ""]:
        return 2 * jnp.pi**2 * self.major_radius * self.minor_radius**2

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        return 4 * jnp.pi**2 * self.major_radius * self.minor_radius

    def _sdf(self, x):
        h, rho = _axial_radial(x, self.center, self.unit_axis)
        return safe_norm(jnp.stack([rho - self.major_radius, h])) - self.minor_radius

    def _boundary_point(self, key: PRNGKeyArray):
        # Surface element (R + r cos v) dv dphi: phi is uniform and v has CDF
        # F(v) = (R v + r sin v) / (2 pi R).  Invert F by bisection with stopped gradients, then
        # take one Newton step with live parameters so dv/d(R, r) follows the implicit
        # function theorem and the sample stays reparameterised.
        dtype = self.center.dtype
        big, small = self.major_radius, self.minor_radius
        u = self.unit_axis
        e1, e2 = orthonormal_frame(u)
        q, w = jax.random.uniform(key, (2,), dtype)
        target = 2 * jnp.pi * q

        def residual(v, R, r):
            return v + (r / R) * jnp.sin(v) - target

        sR, sr = jax.lax.stop_gradient((big, small))
        zero = jnp.zeros((), dtype)
        v0 = bisect_increasing(
            lambda v: residual(v, sR, sr), zero, zero + 2 * jnp.pi, bisection_steps(dtype)
        )
        v = v0 - residual(v0, big, small) / (1 + (small / big) * jnp.cos(v0))
        phi = 2 * jnp.pi * w
        radial = jnp.cos(phi) * e1 + jnp.sin(phi) * e2
        normal = jnp.cos(v) * radial + jnp.sin(v) * u
        point = self.center + big * radial + small * normal
        return point, normal, self.boundary_measure

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        return bounding_box_interior(self, n, key)
