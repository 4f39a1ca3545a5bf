"""Sharp CSG: union (min), intersection (max) and difference (max(a, -b)).

Where each node's distance is exact (|value| is the true distance to the result's boundary)
and where it is only a 1-Lipschitz bound with the right sign (|value| <= true distance):

| node         | exact                         | bound                                   |
|--------------|-------------------------------|-----------------------------------------|
| union        | outside the union             | inside (true depth can be larger)       |
| intersection | inside the intersection       | outside (true distance can be larger)   |
| difference   | inside A - B                  | outside                                 |

These hold when the operands' SDFs are exact; for nested trees the claim composes on the same
side (e.g. a difference of differences is exact inside).  `contains` is exact set logic
everywhere, because min/max preserve the sign of the operands.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractGeometry, MeasureEstimate, no_closed_form
from ..sampling import (
    band_boundary_measure_estimate,
    band_boundary_quadrature,
    bounding_box_interior,
    box_measure_estimate,
    csg_boundary_measure_estimate,
    csg_boundary_quadrature,
    csg_measure_estimate,
)


def _check_operands(a, b, op: str) -> None:
    for name, g in (("a", a), ("b", b)):
        if not isinstance(g, AbstractGeometry):
            raise ValueError(
                f"{op}: operand {name} must be an opifex geometry, got {type(g).__name__}"
            )
    if a.dim != b.dim:
        raise ValueError(f"{op}: operands must have the same dimension, got {a.dim}D and {b.dim}D")


def hull_bounds(ba: Array, bb: Array, grow: Array | float = 0.0) -> Array:
    """Smallest box containing both boxes, padded by `grow`."""
    lo = jnp.minimum(ba[:, 0], bb[:, 0]) - grow
    return jnp.stack([lo, jnp.maximum(ba[:, 1], bb[:, 1]) + grow], -1)


def overlap_bounds(ba: Array, bb: Array) -> Array:
    """Intersection of two boxes (a flat box where they do not overlap)."""
    lo = jnp.maximum(ba[:, 0], bb[:, 0])
    return jnp.stack([lo, jnp.maximum(jnp.minimum(ba[:, 1], bb[:, 1]), lo)], -1)


class AbstractCSG(AbstractGeometry):
    """A binary CSG node over operands `a` and `b`."""

    a: eqx.AbstractVar[AbstractGeometry]
    b: eqx.AbstractVar[AbstractGeometry]
    op_name: ClassVar[str]  # the public function's name, used in error messages

    def __check_init__(self):
        _check_operands(self.a, self.b, self.op_name)

    @property
    def dim(self) -> int:
        return self.a.dim

    @property
    def _piecewise_boundary(self) -> bool:
        return self.a._piecewise_boundary and self.b._piecewise_boundary

    def _boundary_pieces(self, m: int, key: PRNGKeyArray):
        ka, kb = jax.random.split(key)
        pieces = zip(self.a._boundary_pieces(m, ka), self.b._boundary_pieces(m, kb), strict=True)
        return tuple(jnp.concatenate(pair) for pair in pieces)

    # the orientation of b's leaves in the result: -1 where b is subtracted
    b_orientation: ClassVar[float] = 1.0

    def _leaf_sdfs(self, x):
        return jnp.concatenate([self.a._leaf_sdfs(x), self.b_orientation * self.b._leaf_sdfs(x)])

    @property
    def measure(self) -> Float[Array, ""]:
        """Exact area of a 2D tree of rectangles, polygons and circles (boundary integration
        over the leaves' arrangement, `_planar_measure`); other trees raise ValueError."""
        from ._planar_measure import exact_planar_measures, is_exact_planar

        if is_exact_planar(self):
            return exact_planar_measures(self)[0]
        raise no_closed_form(self, "area / volume", "measure_estimate")

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        """Exact perimeter where `measure` is exact; other trees raise ValueError."""
        from ._planar_measure import exact_planar_measures, is_exact_planar

        if is_exact_planar(self):
            return exact_planar_measures(self)[1]
        raise no_closed_form(self, "boundary measure", "boundary_measure_estimate")

    def _boundary_quadrature(self, n: int, key: PRNGKeyArray):
        if self._piecewise_boundary:
            return csg_boundary_quadrature(self, n, key)
        return band_boundary_quadrature(self, n, key)  # a smooth blend somewhere below

    def _measure_estimate(self, n: int, key: PRNGKeyArray):
        from ._planar_measure import is_exact_planar, planar_measures

        if is_exact_planar(self):
            area = planar_measures(self)[0]
            return MeasureEstimate(area, jnp.zeros_like(area))
        if self._piecewise_boundary:
            return csg_measure_estimate(self, n, key)
        return box_measure_estimate(self, n, key)

    def _boundary_measure_estimate(self, n: int, key: PRNGKeyArray):
        from ._planar_measure import is_exact_planar, planar_measures

        if is_exact_planar(self):
            perimeter = planar_measures(self)[1]
            return MeasureEstimate(perimeter, jnp.zeros_like(perimeter))
        if self._piecewise_boundary:
            return csg_boundary_measure_estimate(self, n, key)
        return band_boundary_measure_estimate(self, n, key)

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        return bounding_box_interior(self, n, key)


class Union(AbstractCSG):
    """A ∪ B, SDF min(a, b): exact outside, a bound inside."""

    a: AbstractGeometry
    b: AbstractGeometry

    op_name: ClassVar[str] = "union"

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        return hull_bounds(self.a.bounds, self.b.bounds)

    def _sdf(self, x):
        return jnp.minimum(self.a._sdf(x), self.b._sdf(x))


class Intersection(AbstractCSG):
    """A ∩ B, SDF max(a, b): exact inside, a bound outside."""

    a: AbstractGeometry
    b: AbstractGeometry

    op_name: ClassVar[str] = "intersection"

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        return overlap_bounds(self.a.bounds, self.b.bounds)

    def _sdf(self, x):
        return jnp.maximum(self.a._sdf(x), self.b._sdf(x))


class Difference(AbstractCSG):
    """A - B, SDF max(a, -b): exact inside, a bound outside."""

    a: AbstractGeometry
    b: AbstractGeometry

    op_name: ClassVar[str] = "difference"
    b_orientation: ClassVar[float] = -1.0

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        return self.a.bounds

    def _sdf(self, x):
        return jnp.maximum(self.a._sdf(x), -self.b._sdf(x))


def union(first: AbstractGeometry, *others: AbstractGeometry) -> AbstractGeometry:
    """Union of two or more geometries (folded left): `union(a, b, c) == (a | b) | c`."""
    if not others:
        raise ValueError("union needs at least two geometries")
    out = first
    for g in others:
        out = Union(out, g)
    return out


def intersection(first: AbstractGeometry, *others: AbstractGeometry) -> AbstractGeometry:
    """Intersection of two or more geometries (folded left)."""
    if not others:
        raise ValueError("intersection needs at least two geometries")
    out = first
    for g in others:
        out = Intersection(out, g)
    return out


def difference(first: AbstractGeometry, *others: AbstractGeometry) -> AbstractGeometry:
    """`first` minus each of `others` in turn: `difference(a, b, c) == (a - b) - c`."""
    if not others:
        raise ValueError("difference needs at least two geometries")
    out = first
    for g in others:
        out = Difference(out, g)
    return out
