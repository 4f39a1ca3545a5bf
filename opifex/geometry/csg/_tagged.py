"""Boundary tags: names for parts of a boundary that survive CSG.

`tag(shape, "wall")` wraps any geometry in a `Tagged` node.  The node changes nothing about
the region (same SDF, bounds and samplers); it labels the boundary of every primitive below
it that has no tag of its own yet.  After any sharp CSG the result's boundary is made of
pieces of those primitive boundaries, so each surviving piece keeps its name:

    outer = tag(Circle(c, 1.0), "wall")
    slot = tag(Rectangle(c, 0.2, 1.5), "symmetry")
    domain = outer - slot          # "wall": the outer arc; "symmetry": the slot's edges

`tagged_boundary_quadrature(domain, "wall", n, key)` samples that part only, uniformly in
arc length / area, with the domain's outward normals and weights summing to the part's
measure.  A predicate on points selects a part too (`lambda x: x[0] < 0`).  An inner tag
wins over an outer one, so `tag(tag(a, "inlet") | b, "wall")` names a's boundary "inlet"
and b's "wall".
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractGeometry, AbstractPrimitive, BoundarySample, _check_n_points
from ..sampling import csg_boundary_quadrature
from ._ball_union import BallUnion
from ._boolean import AbstractCSG
from ._posed import Posed, Scaled


class Tagged(AbstractGeometry):
    """`shape` with the name `tag` on the untagged parts of its boundary (region unchanged)."""

    shape: AbstractGeometry
    tag: str = eqx.field(static=True)

    def __check_init__(self):
        if not isinstance(self.shape, AbstractGeometry):
            raise ValueError(f"shape must be an opifex geometry, got {type(self.shape).__name__}")
        if not isinstance(self.tag, str) or not self.tag:
            raise ValueError(f"tag must be a non-empty string, got {self.tag!r}")

    @property
    def dim(self) -> int:
        return self.shape.dim

    @property
    def bounds(self) -> Float[Array, "dim 2"]:
        return self.shape.bounds

    @property
    def _piecewise_boundary(self) -> bool:
        return self.shape._piecewise_boundary

    def _sdf(self, x):
        return self.shape._sdf(x)

    def _leaf_sdfs(self, x):
        return self.shape._leaf_sdfs(x)

    @property
    def measure(self) -> Float[Array, ""]:
        return self.shape.measure

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        return self.shape.boundary_measure

    def _measure_estimate(self, n: int, key: PRNGKeyArray):
        return self.shape._measure_estimate(n, key)

    def _boundary_measure_estimate(self, n: int, key: PRNGKeyArray):
        return self.shape._boundary_measure_estimate(n, key)

    def _boundary_quadrature(self, n: int, key: PRNGKeyArray) -> BoundarySample:
        return self.shape._boundary_quadrature(n, key)

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        return self.shape._sample_interior(n, key)

    def _boundary_pieces(self, m: int, key: PRNGKeyArray):
        return self.shape._boundary_pieces(m, key)


def tag(shape: AbstractGeometry, name: str) -> Tagged:
    """Name the (so far untagged) boundary of `shape` `name`; see the module docstring."""
    return Tagged(shape, name)


def leaf_tags(geometry: AbstractGeometry) -> tuple[str | None, ...]:
    """The tag of each primitive leaf, in the order of `geometry._boundary_pieces` (None for
    untagged leaves).  Static: it reads only the tree's structure."""
    if isinstance(geometry, Tagged):
        return tuple(geometry.tag if t is None else t for t in leaf_tags(geometry.shape))
    if isinstance(geometry, AbstractCSG):
        return leaf_tags(geometry.a) + leaf_tags(geometry.b)
    if isinstance(geometry, (Posed, Scaled)):
        return leaf_tags(geometry.shape)
    if isinstance(geometry, (AbstractPrimitive, BallUnion)):
        return (None,)  # one block of candidates each
    raise ValueError(
        f"boundary tags need a boundary made of primitive pieces (sharp CSG of primitives); "
        f"a {type(geometry).__name__} is not"
    )


def boundary_tags(geometry: AbstractGeometry) -> tuple[str, ...]:
    """The distinct boundary tags present in a geometry, in first-appearance order."""
    if not geometry._piecewise_boundary:
        return ()
    return tuple(dict.fromkeys(t for t in leaf_tags(geometry) if t is not None))


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _part_quadrature(geometry, mask, predicate, n, key):
    return csg_boundary_quadrature(
        geometry,
        n,
        key,
        leaf_mask=mask,
        predicate=predicate,
        what=(
            "points on the boundary part (a part can be empty: a boundary piece several "
            "leaves carry takes the tag of the first of them)"
        ),
    )


def tagged_boundary_quadrature(
    geometry: AbstractGeometry,
    boundary: str | Sequence[str] | Callable[[Array], Array] | None,
    n_points: int,
    key: PRNGKeyArray,
) -> BoundarySample:
    """Uniform points on a named part of the boundary, with outward normals and weights.

    Args:
        geometry: a sharp CSG tree of primitives (possibly posed / scaled / tagged).
        boundary: a tag, a sequence of tags (their union), a predicate `f(point) -> bool` on
            one point of shape (dim,), or None for the whole boundary.
        n_points: static number of points.
        key: PRNG key.

    Returns:
        A `BoundarySample` whose weights sum to a Monte-Carlo estimate of the part's measure.
        Unknown tags raise ValueError listing the tags present.
    """
    n = _check_n_points(n_points)
    if not geometry._piecewise_boundary:
        raise ValueError(
            "tagged boundary sampling needs a boundary made of primitive pieces; smooth blends "
            "have none (sample the whole boundary with `boundary_quadrature` instead)"
        )
    tags = leaf_tags(geometry)
    mask, predicate = None, None
    if isinstance(boundary, str) or (
        isinstance(boundary, Sequence) and all(isinstance(b, str) for b in boundary)
    ):
        names = (boundary,) if isinstance(boundary, str) else tuple(boundary)
        missing = [b for b in names if b not in tags]
        if missing:
            present = boundary_tags(geometry)
            raise ValueError(
                f"boundary {missing[0]!r} is not a tag of this geometry; tags present: "
                f"{list(present) if present else 'none (name parts with opifex.geometry.tag)'}"
            )
        mask = tuple(t in names for t in tags)
    elif callable(boundary):
        predicate = boundary
    elif boundary is not None:
        raise ValueError(
            f"boundary must be a tag, a sequence of tags, a predicate or None, got {boundary!r}"
        )
    return _part_quadrature(geometry, mask, predicate, n, key)
