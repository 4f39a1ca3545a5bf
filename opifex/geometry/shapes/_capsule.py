"""Capsules (a segment swept by a ball) in 2D (stadium) and 3D."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractPrimitive, piece_choice
from .._numerics import safe_div, safe_norm, safe_normalize, vdot
from .._validation import check_shape, finite, positive
from ..sampling import bounding_box_interior
from ._ball import unit_ball_volume


class Capsule(AbstractPrimitive):
    """Points within `radius` of the segment `start`-`end` (shape `(dim,)` each, dim 2 or 3).

    SDF: distance to the segment minus the radius (Quilez, capsule / line segment), exact.
    """

    start: Float[Array, " dim"] = eqx.field(converter=finite("start"))
    end: Float[Array, " dim"] = eqx.field(converter=finite("end"))
    radius: Float[Array, ""] = eqx.field(converter=positive("radius"))

    def __check_init__(self):
        shape = jnp.shape(self.start)
        if shape not in ((2,), (3,)):
            raise ValueError(f"Capsule start must have shape (2,) or (3,), got shape {shape}")
        check_shape(self.end, shape, "Capsule end")
        check_shape(self.radius, (), "Capsule radius")

    @property
    def dim(self) -> int:
        return self.start.shape[-1]

    @property
    def length(self) -> Float[Array, ""]:
        return safe_norm(self.end - self.start)

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        lo = jnp.minimum(self.start, self.end) - self.radius
        hi = jnp.maximum(self.start, self.end) + self.radius
        return jnp.stack([lo, hi], -1)

    def _lateral_measure(self):
        d = self.dim
        # length times the measure of the (d-2)-sphere of radius r
        return self.length * (d - 1) * unit_ball_volume(d - 1) * self.radius ** (d - 2)

    def _cap_measure(self):
        d = self.dim
        return d * unit_ball_volume(d) * self.radius ** (d - 1)

    @property
    def measure(self) -> Float[Array, ""]:
        d = self.dim
        return (
            self.length * unit_ball_volume(d - 1) * self.radius ** (d - 1)
            + unit_ball_volume(d) * self.radius**d
        )

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        return self._lateral_measure() + self._cap_measure()

    def _sdf(self, x):
        pa, ba = x - self.start, self.end - self.start
        t = jnp.clip(safe_div(vdot(pa, ba), vdot(ba, ba)), 0.0, 1.0)
        return safe_norm(pa - t * ba) - self.radius

    def _boundary_point(self, key: PRNGKeyArray):
        dtype = self.start.dtype
        k_sel, k_t, k_g = jax.random.split(key, 3)
        lateral, cap = self._lateral_measure(), self._cap_measure()
        piece, weight = piece_choice(
            jax.random.uniform(k_sel, (), dtype), jnp.stack([lateral, cap])
        )
        on_side = piece == 0
        axis = safe_normalize(self.end - self.start)
        g = safe_normalize(jax.random.normal(k_g, (self.dim,), dtype))
        # a Gaussian projected off the axis is uniform on the circle (sphere) around it
        perp = safe_normalize(g - vdot(g, axis) * axis)
        t = jax.random.uniform(k_t, (), dtype)
        side_point = self.start + t * (self.end - self.start) + self.radius * perp
        end_cap = vdot(g, axis) >= 0
        cap_center = jnp.where(end_cap, self.end, self.start)
        cap_point = cap_center + self.radius * g
        point = jnp.where(on_side, side_point, cap_point)
        return point, jnp.where(on_side, perp, g), weight

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        return bounding_box_interior(self, n, key)
