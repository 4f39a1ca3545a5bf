"""Which candidate points on the leaves' boundaries are on a CSG result's boundary, once.

A sharp CSG tree's boundary is made of pieces of its primitive leaves' boundaries.  Candidates
are drawn uniformly on the union of every leaf's boundary (a leaf chosen in proportion to its
measure, then a uniform point on it) and kept by three tests:

1. On the result's boundary: the tree's SDF vanishes there (the CSG set logic: a union keeps a
   leaf's points not strictly inside the other operand, a difference keeps A's points outside
   B and B's points inside A).
2. Two-sided: the tree's SDF has opposite signs a small step to either side along the leaf's
   normal, rising in the direction of the leaf's oriented normal (below).  This rejects
   pieces that operands share from opposite sides, such as the inner seam of two rectangles
   placed side by side (interior to their union although the SDF vanishes there), or a
   subtracted box flush with the inside of a face, and a leaf's piece that lies on the
   result's boundary seen from the wrong side (an edge of an empty intersection's operand
   flush with another leaf's edge), which the other leaf carries with the right normal.
3. Owned (the coincident-piece rule, DESIGN.md section 10): where several leaves carry the same
   piece of the result's boundary with the same *oriented* normal (flush outer edges of an
   L-shape built from two rectangles, `C | C`, a subtracted neighbour touching from outside,
   stacked boxes), the point is counted once, by the first of those leaves in the order of
   `_boundary_pieces` (left to right in the expression); the others' candidates there are
   dropped.  Tags follow that owner.  A leaf's oriented normal is its outward normal, flipped
   once for each subtracted operand above it (`_leaf_sdfs`), which is the result's outward
   normal where the piece survives.

Without rule 3 every coincident piece is sampled and weighted once per leaf carrying it
(measured before the rule: the L-shape's perimeter came out 10.01 instead of 8, `C | C` 2x).

All three tests use the same three evaluations of the leaves' oriented SDFs, at the candidate
and a step `h` to either side along its leaf's normal; the tree's own SDF is their min/max
combination (`combine_leaves`, equal to `geometry._sdf` to the last bit), so each candidate
costs what the tree's SDF at three points cost before the rule.  A leaf j carries the
candidate with the same oriented normal as
its own leaf i when |o_j| <= tol there and o_j(x + h n) - o_j(x - h n) has the sign of
o_i(x + h n) - o_i(x - h n) with magnitude above h (normals within 60 degrees; coincident
pieces have equal normals, so the margin only excludes transversal crossings, a set of
measure zero).  `keep_test` applies the three tests to given points; the exact planar
measures (`opifex.geometry.csg._planar_measure`) classify arrangement pieces with it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from .._numerics import _UNROLL, eps


class Candidates(NamedTuple):
    """Proposals on the leaves' boundaries and which of them are on the result's boundary.

    `points` and `normals` are reparameterised (differentiable in the parameters) unless the
    caller stops their gradients; `normals` are oriented (the result's outward normal where a
    point is kept); `keep` and `total` carry no gradient.
    """

    points: Float[Array, "m dim"]
    normals: Float[Array, "m dim"]
    keep: Bool[Array, " m"]
    total: Float[Array, ""]  # measure of the union of the proposing leaves' boundaries


def tolerance(geometry) -> Array:
    """On-boundary tolerance: 256 ulp of the geometry's extent."""
    bounds = jax.lax.stop_gradient(geometry.bounds)
    scale = jnp.max(jnp.abs(bounds))
    return 256 * eps(bounds.dtype) * (1 + scale)


def combine_leaves(geometry, values: Float[Array, "... k"], negated: bool = False) -> Array:
    """The tree's SDF from its leaves' oriented SDFs (`_leaf_sdfs`), exactly.

    A union is a min and an intersection or difference a max of its operands' SDFs; under an
    odd number of subtractions the operand's values arrive negated, and by De Morgan the node
    is then the other extremum (-min(a, b) = max(-a, -b)).  Rigid motions and tags do not
    change values, and a uniform scaling by s > 0 multiplies every leaf's value by s, which
    commutes with min and max (rounding is monotone), so the result equals `_sdf`
    bit for bit.  Static recursion over the tree's structure.
    """
    from ..csg import Difference, Intersection, Posed, Scaled, Tagged, Union

    if isinstance(geometry, (Posed, Scaled, Tagged)):
        return combine_leaves(geometry.shape, values, negated)
    if isinstance(geometry, (Union, Intersection, Difference)):
        k = _leaf_count(geometry.a)
        a = combine_leaves(geometry.a, values[..., :k], negated)
        b_negated = negated != isinstance(geometry, Difference)
        b = combine_leaves(geometry.b, values[..., k:], b_negated)
        take_min = isinstance(geometry, Union) != negated
        return jnp.minimum(a, b) if take_min else jnp.maximum(a, b)
    return values[..., 0]  # a leaf: one primitive or one BallUnion


def _leaf_count(geometry) -> int:
    from ..csg import Difference, Intersection, Posed, Scaled, Tagged, Union

    if isinstance(geometry, (Posed, Scaled, Tagged)):
        return _leaf_count(geometry.shape)
    if isinstance(geometry, (Union, Intersection, Difference)):
        return _leaf_count(geometry.a) + _leaf_count(geometry.b)
    return 1


def boundary_candidates(
    geometry,
    m: int,
    key: PRNGKeyArray,
    leaf_mask: tuple[bool, ...] | None = None,
    predicate: Callable[[Array], Array] | None = None,
) -> Candidates:
    """`m` uniform proposals on the boundaries of the leaves (those in `leaf_mask`, default
    all) of a sharp CSG tree, with the keep test of the module docstring (and `predicate`)."""
    k_pieces, k_leaf = jax.random.split(key)
    points, normals, measures = geometry._boundary_pieces(m, k_pieces)
    leaf_measure = jax.lax.stop_gradient(measures.reshape(-1, m)[:, 0])
    n_leaves = leaf_measure.shape[0]
    if leaf_mask is not None:
        if len(leaf_mask) != n_leaves:
            raise ValueError(f"leaf_mask has {len(leaf_mask)} entries for {n_leaves} leaves")
        leaf_measure = jnp.where(jnp.asarray(leaf_mask), leaf_measure, 0.0)
    leaf = jax.random.categorical(k_leaf, jnp.log(leaf_measure), shape=(m,))
    pick = leaf * m + jnp.arange(m)
    points, normals = points[pick], normals[pick]

    x = jax.lax.stop_gradient(points)
    keep, own_slope = keep_test(geometry, x, normals, leaf)
    if predicate is not None:
        keep = keep & jax.vmap(predicate)(x)
    orientation = jnp.where(own_slope > 0, 1.0, -1.0).astype(normals.dtype)[:, None]
    keep = jax.lax.stop_gradient(keep)
    return Candidates(points, orientation * normals, keep, jnp.sum(leaf_measure))


def keep_test(
    geometry,
    x: Float[Array, "m dim"],
    normals: Float[Array, "m dim"],
    leaf: Array,
    stacked: bool = False,
) -> tuple[Bool[Array, " m"], Float[Array, " m"]]:
    """The three keep tests of the module docstring for points `x` on the boundaries of the
    leaves `leaf` (shape `(m,)`, indices in `_leaf_sdfs` order) with those leaves' normals.

    Returns whether each point is kept (on the result's boundary, two-sided, owned by its
    leaf) and its own leaf's oriented slope o_i(x + h n) - o_i(x - h n), whose sign orients
    `normals` as the result's outward normal.  `normals` of either sign give the same answer.
    Pass stopped points: the tests are not differentiable.

    `stacked` (static) evaluates the leaves' SDFs in one vmapped call on the three point sets
    stacked: the same values, and a third of the program to compile (measured: 4.9 s -> 2.2 s
    for a tree of two 8-gons and two rectangles), but slower to run on many points (a slotted
    annulus' boundary sampler, 10^5 points: 157 ms -> 200 ms).  The samplers keep three calls;
    the exact planar measures, which test a few thousand points, stack.
    """
    m = x.shape[0]
    tol = tolerance(geometry)
    step = 16 * tol * jax.lax.stop_gradient(normals)
    leaves = jax.vmap(geometry._leaf_sdfs)
    if stacked:
        o0, o_plus, o_minus = jnp.split(leaves(jnp.concatenate([x, x + step, x - step])), 3)
    else:
        o0, o_plus, o_minus = leaves(x), leaves(x + step), leaves(x - step)  # (m, k) each
    n_leaves = o0.shape[1]
    d0, d_plus, d_minus = (combine_leaves(geometry, o) for o in (o0, o_plus, o_minus))
    slope = o_plus - o_minus
    if n_leaves <= _UNROLL:
        # columns one by one: XLA on CPU reduces a short minor axis slowly (see `vsum`)
        cols = [slope[:, j] for j in range(n_leaves)]
        own_slope = sum(jnp.where(leaf == j, cols[j], 0.0) for j in range(n_leaves))
        taken = jnp.zeros(m, bool)
        for j in range(n_leaves - 1):
            carries = (jnp.abs(o0[:, j]) <= tol) & (cols[j] * own_slope > 0)
            taken = taken | (carries & (jnp.abs(cols[j]) > 16 * tol) & (j < leaf))
    else:
        own_slope = jnp.take_along_axis(slope, leaf[:, None], axis=1)[:, 0]
        carries = (jnp.abs(o0) <= tol) & (slope * own_slope[:, None] > 0)
        carries = carries & (jnp.abs(slope) > 16 * tol)
        taken = jnp.any(carries & (jnp.arange(n_leaves)[None, :] < leaf[:, None]), axis=1)
    # two-sided *outward along the oriented normal*: the tree's SDF must rise across the point
    # in the direction the leaf's own oriented SDF rises.  A leaf whose piece lies on the
    # result's boundary from the wrong side (the edge of an operand of an empty intersection
    # flush with another leaf's edge) is not where the result's boundary comes from; the
    # leaf that is carries it with the right normal.  Without the direction test such a
    # piece was counted twice (measured: 6.5 instead of 6.0 on a random oracle tree).
    outward = (d_plus > d_minus) == (own_slope > 0)
    on_boundary = (jnp.abs(d0) <= tol) & ((d_plus > 0) != (d_minus > 0)) & outward
    return on_boundary & ~taken, own_slope
