"""Axis-aligned boxes: `Rectangle` (2D) and `Box` (3D) share one implementation."""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractPrimitive, piece_choice
from .._numerics import safe_norm, vmax, vsum
from .._validation import check_shape, finite, positive


@jax.custom_jvp
def box_sdf(q: Float[Array, " dim"]) -> Float[Array, ""]:
    """Exact SDF of the centred box with half-sizes h, written in q = |x - c| - h.

    Outside: distance to the nearest face, edge or corner, |max(q, 0)|; inside: the largest
    (least negative) face gap max_i q_i.  (Quilez, "2D/3D distance functions", box.)

    The derivative is written out (a custom JVP): max(q, 0) / |max(q, 0)| outside, the
    indicator of the largest q_i inside and on the boundary (shared among ties).  Left to
    autodiff, the formula's kinks at q_i = 0 split the derivative by comparing q with the
    recomputed min/max, and when XLA evaluates q twice with different rounding (it does at
    lower optimisation levels, with the box's parameters passed as data) neither side
    matches and the gradient on a face comes out exactly zero.  Both branches here are unit
    vectors (or averages of unit vectors), so a face point always gets its face normal.
    """
    return safe_norm(jnp.maximum(q, 0.0)) + jnp.minimum(vmax(q), 0.0)


@box_sdf.defjvp
def _box_sdf_jvp(primals, tangents):
    (q,), (t,) = primals, tangents
    outer = jnp.maximum(q, 0.0)
    dist = safe_norm(outer)
    outside = dist > 0  # safe_norm's own threshold: a vanishing outer part is "on the box"
    toward = outer / jnp.where(outside, dist, 1.0)
    # largest component, ties shared: entry i wins if it is >= every entry (inputs compared
    # with each other, never with a recomputed maximum)
    wins = jnp.all(q[:, None] >= q[None, :], axis=1).astype(q.dtype)
    face = wins / jnp.maximum(vsum(wins), 1.0)
    grad = jnp.where(outside, toward, face)
    return box_sdf(q), vsum(grad * t)


class AbstractBox(AbstractPrimitive):
    """Axis-aligned box `center +- half_size`."""

    center: eqx.AbstractVar[Float[Array, " dim"]]

    @property
    @abc.abstractmethod
    def half_size(self) -> Float[Array, " dim"]:
        """Half edge lengths, shape `(dim,)`."""

    @property
    def dim(self) -> int:
        return self.center.shape[-1]

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        h = self.half_size
        return jnp.stack([self.center - h, self.center + h], axis=-1)

    @property
    def measure(self) -> Float[Array, ""]:
        return jnp.prod(2 * self.half_size)

    def _face_measures(self) -> Float[Array, " dim"]:
        full = 2 * self.half_size
        # face normal to axis i has measure prod_{j != i} full_j
        return jnp.stack([jnp.prod(jnp.delete(full, i)) for i in range(self.dim)])

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        return 2 * jnp.sum(self._face_measures())

    def _sdf(self, x):
        return box_sdf(jnp.abs(x - self.center) - self.half_size)

    def _boundary_point(self, key: PRNGKeyArray):
        dtype = self.center.dtype
        k_face, k_pos = jax.random.split(key)
        # face 2i is the -e_i face, 2i+1 the +e_i face; pick one in proportion to its measure
        u_face = jax.random.uniform(k_face, (), dtype)
        face, weight = piece_choice(u_face, jnp.repeat(self._face_measures(), 2))
        axis, sign = face // 2, jnp.where(face % 2 == 1, 1.0, -1.0).astype(dtype)
        on_axis = jnp.arange(self.dim) == axis
        u = jax.random.uniform(k_pos, (self.dim,), dtype, -1.0, 1.0)
        local = jnp.where(on_axis, sign, u)
        normal = jnp.where(on_axis, sign, 0.0).astype(dtype)
        return self.center + local * self.half_size, normal, weight

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        u = jax.random.uniform(key, (n, self.dim), self.center.dtype, -1.0, 1.0)
        return self.center[None, :] + u * self.half_size[None, :]


class Rectangle(AbstractBox):
    """Axis-aligned rectangle of `width` (x) and `height` (y) centred at `center`."""

    center: Float[Array, "2"] = eqx.field(converter=finite("center"))
    width: Float[Array, ""] = eqx.field(converter=positive("width"))
    height: Float[Array, ""] = eqx.field(converter=positive("height"))

    def __check_init__(self):
        check_shape(self.center, (2,), "Rectangle center")
        check_shape(self.width, (), "Rectangle width")
        check_shape(self.height, (), "Rectangle height")

    @property
    def half_size(self) -> Float[Array, "2"]:
        return 0.5 * jnp.stack([self.width, self.height]).astype(self.center.dtype)


class Box(AbstractBox):
    """Axis-aligned box with edge lengths `size` (shape `(3,)`) centred at `center`."""

    center: Float[Array, "3"] = eqx.field(converter=finite("center"))
    size: Float[Array, "3"] = eqx.field(converter=positive("size"))

    def __check_init__(self):
        check_shape(self.center, (3,), "Box center")
        check_shape(self.size, (3,), "Box size")

    @property
    def half_size(self) -> Float[Array, "3"]:
        return 0.5 * self.size
