"""Smooth CSG: booleans blended over an explicit radius `k` (k = 0 is the sharp operation).

The blend is Quilez's quadratic polynomial smooth minimum ("smooth minimum", 2013):
with h = clip(1/2 + (b - a) / (2k), 0, 1),  smin(a, b) = mix(b, a, h) - k h (1 - h).
Its gradient is the convex combination h grad a + (1 - h) grad b, so the result is
1-Lipschitz (a valid distance bound) whenever the operands are; it equals the sharp min where
|a - b| >= k and is below it by at most k / 4.  Smooth results are bounds, not exact
distances, and their boundary sampling uses the coarea band sampler.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractGeometry, no_closed_form
from .._validation import check_shape, non_negative
from ..sampling import (
    band_boundary_measure_estimate,
    band_boundary_quadrature,
    bounding_box_interior,
    box_measure_estimate,
)
from ._boolean import _check_operands, hull_bounds, overlap_bounds


def smooth_min(a: Array, b: Array, k: Array) -> Array:
    """Quadratic smooth minimum with blend radius `k >= 0` (k = 0: `minimum`)."""
    blended = k > 0
    safe_k = jnp.where(blended, k, 1.0)
    h = jnp.clip(0.5 + 0.5 * (b - a) / safe_k, 0.0, 1.0)
    smooth = b + h * (a - b) - safe_k * h * (1.0 - h)
    return jnp.where(blended, smooth, jnp.minimum(a, b))


class AbstractSmoothCSG(AbstractGeometry):
    """A binary smooth CSG node with blend radius `k`."""

    a: eqx.AbstractVar[AbstractGeometry]
    b: eqx.AbstractVar[AbstractGeometry]
    k: eqx.AbstractVar[Float[Array, ""]]
    op_name: ClassVar[str]  # the public function's name, used in error messages

    def __check_init__(self):
        _check_operands(self.a, self.b, self.op_name)
        check_shape(self.k, (), f"{self.op_name} k")

    @property
    def dim(self) -> int:
        return self.a.dim

    @property
    def _piecewise_boundary(self) -> bool:
        return False

    def _boundary_pieces(self, m: int, key: PRNGKeyArray):
        # never called: `_piecewise_boundary` is False, so parents use the band sampler
        raise NotImplementedError("a smooth blend's boundary is not made of primitive pieces")

    def _leaf_sdfs(self, x):
        raise NotImplementedError("a smooth blend's boundary is not made of primitive pieces")

    @property
    def measure(self) -> Float[Array, ""]:
        raise no_closed_form(self, "area / volume", "measure_estimate")

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        raise no_closed_form(self, "boundary measure", "boundary_measure_estimate")

    def _boundary_quadrature(self, n: int, key: PRNGKeyArray):
        return band_boundary_quadrature(self, n, key)

    def _measure_estimate(self, n: int, key: PRNGKeyArray):
        return box_measure_estimate(self, n, key)

    def _boundary_measure_estimate(self, n: int, key: PRNGKeyArray):
        return band_boundary_measure_estimate(self, n, key)

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        return bounding_box_interior(self, n, key)


def _k_converter(x):
    return non_negative("k")(x)


class SmoothUnion(AbstractSmoothCSG):
    """A ∪ B blended over radius k: SDF smin(a, b) (a 1-Lipschitz bound)."""

    a: AbstractGeometry
    b: AbstractGeometry
    k: Float[Array, ""] = eqx.field(converter=_k_converter)

    op_name: ClassVar[str] = "smooth_union"

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        return hull_bounds(self.a.bounds, self.b.bounds, self.k / 4)  # smin >= min - k/4

    def _sdf(self, x):
        return smooth_min(self.a._sdf(x), self.b._sdf(x), self.k)


class SmoothIntersection(AbstractSmoothCSG):
    """A ∩ B blended over radius k: SDF -smin(-a, -b)."""

    a: AbstractGeometry
    b: AbstractGeometry
    k: Float[Array, ""] = eqx.field(converter=_k_converter)

    op_name: ClassVar[str] = "smooth_intersection"

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        return overlap_bounds(self.a.bounds, self.b.bounds)

    def _sdf(self, x):
        return -smooth_min(-self.a._sdf(x), -self.b._sdf(x), self.k)


class SmoothDifference(AbstractSmoothCSG):
    """A - B blended over radius k: SDF -smin(-a, b)."""

    a: AbstractGeometry
    b: AbstractGeometry
    k: Float[Array, ""] = eqx.field(converter=_k_converter)

    op_name: ClassVar[str] = "smooth_difference"

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        return self.a.bounds

    def _sdf(self, x):
        return -smooth_min(-self.a._sdf(x), self.b._sdf(x), self.k)


def smooth_union(a: AbstractGeometry, b: AbstractGeometry, k) -> SmoothUnion:
    """Union blended over radius `k >= 0`."""
    return SmoothUnion(a, b, k)


def smooth_intersection(a: AbstractGeometry, b: AbstractGeometry, k) -> SmoothIntersection:
    """Intersection blended over radius `k >= 0`."""
    return SmoothIntersection(a, b, k)


def smooth_difference(a: AbstractGeometry, b: AbstractGeometry, k) -> SmoothDifference:
    """`a` minus `b` blended over radius `k >= 0`."""
    return SmoothDifference(a, b, k)
