"""Exact area and perimeter of 2D sharp CSG trees of rectangles, polygons and circles.

The boundary of a sharp CSG result is made of pieces of its leaves' boundaries.  Cut every
leaf's boundary (its edges; a full circle) at every point where another leaf's boundary
meets it.  Between two consecutive cuts a piece crosses no other leaf's boundary, so which
side of every other leaf it is on, and hence whether it is part of the result's boundary, is
the same along it: one keep test at its midpoint classifies the whole sub-interval.  The test
is the samplers' own (`sampling._pieces.keep_test`: on the boundary, two-sided across the
normal, owned by the first leaf carrying it with the same oriented normal), so `measure`,
`boundary_measure`, the samplers and the tags follow one coincident-piece rule.

A kept sub-interval traversed along its oriented tangent (the result's outward normal turned
by +90 degrees) has the region on its left, so the kept sub-intervals form the result's
boundary as a positively oriented closed curve, and

    perimeter = sum of kept lengths,
    area      = (1/2) closed integral of (x dy - y dx)        (Green's theorem),

both exact for segments and circular arcs (formulas in `_segment_terms`, `_arc_terms`).

Gradients: the cuts are differentiable functions of the parameters (a 2 x 2 solve, a
quadratic's roots, two circles' meeting points) and the classification uses stopped values,
so the derivative of the area is the exact shape derivative (the integral of the normal
velocity over the boundary); at the cuts the moving end points of neighbouring kept pieces
cancel.

Cost: fixed-size arrays whose sizes follow from the tree's structure (one compiled program
per structure).  Every piece is cut against every other leaf's pieces (three cuts per pair of
edges, two per edge and circle or pair of circles), absent cuts included, and every
sub-interval's midpoint costs the tree's SDF at three points: for edges from polygons of
n_i and n_j edges that is O(n_i n_j) midpoints, each testing every leaf, so the method suits
trees of a few tens of leaves and polygons of up to a few hundred edges.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._numerics import eps, safe_sqrt
from ..sampling._pieces import keep_test, tolerance
from ..shapes import Circle, Polygon, Rectangle
from ._boolean import AbstractCSG
from ._posed import Posed, Scaled
from ._tagged import Tagged


class _Segments(NamedTuple):
    """Straight edges in world coordinates, with per-edge data: `direction` is +1 where the
    oriented tangent runs from `starts` to `ends`, -1 where it runs back; `leaf` (static,
    NumPy) is the index of the edge's leaf in `_leaf_sdfs` order."""

    starts: Float[Array, "n 2"]
    ends: Float[Array, "n 2"]
    direction: Float[Array, " n"]
    leaf: np.ndarray


class _Circles(NamedTuple):
    """Full circles in world coordinates; `direction` +1: counter-clockwise."""

    centres: Float[Array, "n 2"]
    radii: Float[Array, " n"]
    direction: Float[Array, " n"]
    leaf: np.ndarray


def _stack(sets: list):
    """One set from several of the same kind (None for none)."""
    if not sets:
        return None
    arrays = (jnp.concatenate([s[k] for s in sets]) for k in range(3))
    return type(sets[0])(*arrays, np.concatenate([s.leaf for s in sets]))


def is_exact_planar(geometry) -> bool:
    """Static: whether `geometry` is a 2D sharp CSG tree whose leaves are all `Rectangle`,
    `Polygon` or `Circle` (under any `Posed`, `Scaled` and `Tagged` nodes)."""
    return geometry.dim == 2 and _leaves_qualify(geometry)


def _leaves_qualify(g) -> bool:
    if isinstance(g, (Posed, Scaled, Tagged)):
        return _leaves_qualify(g.shape)
    if isinstance(g, AbstractCSG):
        return _leaves_qualify(g.a) and _leaves_qualify(g.b)
    return isinstance(g, (Rectangle, Polygon, Circle))


def _world_leaves(g, matrix, offset, scale, orientation: float, first: int = 0) -> list:
    """Every leaf's boundary in world coordinates, one set per leaf, in `_leaf_sdfs` order.

    The map to world coordinates is x -> matrix @ x + offset with matrix = scale * rotation;
    `orientation` is -1 under an odd number of subtracted operands, as in `_leaf_sdfs`;
    `first` is the index of the subtree's first leaf.
    """
    if isinstance(g, Tagged):
        return _world_leaves(g.shape, matrix, offset, scale, orientation, first)
    if isinstance(g, Posed):  # x -> M (R x + t) + b
        t = matrix @ g.translation + offset
        return _world_leaves(g.shape, matrix @ g.rotation, t, scale, orientation, first)
    if isinstance(g, Scaled):  # x -> M (s x) + b
        s = scale * g.factor
        return _world_leaves(g.shape, matrix * g.factor, offset, s, orientation, first)
    if isinstance(g, AbstractCSG):
        a = _world_leaves(g.a, matrix, offset, scale, orientation, first)
        b_orientation = orientation * g.b_orientation
        return a + _world_leaves(g.b, matrix, offset, scale, b_orientation, first + len(a))
    o = jnp.full((1,), orientation, matrix.dtype)
    if isinstance(g, Circle):
        centre = (matrix @ g.center + offset)[None, :]
        return [_Circles(centre, (scale * g.radius)[None], o, np.array([first]))]
    if isinstance(g, Rectangle):
        # counter-clockwise corners: the outward normal is the edge direction turned by -90
        signs = jnp.asarray([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]], matrix.dtype)
        corners = g.center[None, :] + signs * g.half_size[None, :]
        direction = o
    else:  # Polygon, either orientation: the shoelace sign makes its tangent counter-clockwise
        corners = g.vertices
        direction = o * jax.lax.stop_gradient(jnp.sign(g.signed_area))
    world = corners @ matrix.T + offset[None, :]
    n = world.shape[0]
    return [
        _Segments(world, jnp.roll(world, -1, axis=0), jnp.repeat(direction, n), np.full(n, first))
    ]


# ------------------------------------------------------------------ pairwise meeting points
# The kernels act elementwise on (n, m) arrays of scalars, one entry per pair of pieces (this
# set's piece i, the other set's piece j), and return their cuts along a trailing axis.  The
# inputs are broadcast to (n, m) once, outside: vmapping a one-pair kernel over (2,) vectors
# instead slices a vector at every use and broadcasts an unbatched operand at every binary
# operation, and reverse mode turns each into a pad or a reduction (measured, CPU time to
# compile the gradient of the area of two rectangles minus a disc: 5.3-5.7 s that way,
# 4.6-4.7 s this way).


def _segment_segment(px, py, ex, ey, qx, qy, fx, fy, tol):
    """Parameters t in [0, 1] of the points p + t e where segment q + u f meets segment
    p + t e: the crossing of the two lines (Cramer's rule on p + t e = q + u f), and the
    projections of q and q + f where they lie on the segment, so that collinear overlaps
    split exactly at the other segment's ends.  1 (this segment's end) where absent."""
    len_e, len_f = jnp.sqrt(ex * ex + ey * ey), jnp.sqrt(fx * fx + fy * fy)  # both > 0
    den, wx, wy = ex * fy - ey * fx, qx - px, qy - py
    crossing = jnp.abs(den) > eps(den.dtype) * len_e * len_f  # numerically not parallel
    safe_den = jnp.where(crossing, den, 1.0)
    t, u = (wx * fy - wy * fx) / safe_den, (wx * ey - wy * ex) / safe_den
    dt, du = tol / len_e, tol / len_f
    crossing &= (t >= -dt) & (t <= 1 + dt) & (u >= -du) & (u <= 1 + du)
    cuts = [jnp.where(crossing, jnp.clip(t, 0.0, 1.0), 1.0)]
    for zx, zy in ((wx, wy), (wx + fx, wy + fy)):
        s = (zx * ex + zy * ey) / (len_e * len_e)
        on = (jnp.abs(ex * zy - ey * zx) <= tol * len_e) & (s >= -dt) & (s <= 1 + dt)
        cuts.append(jnp.where(on, jnp.clip(s, 0.0, 1.0), 1.0))
    return jnp.stack(cuts, -1)


def _segment_circle(px, py, ex, ey, cx, cy, r, tol):
    """The two roots t of |p - c + t e|^2 = r^2 (trailing axis), whether each is a point of
    the segment, and the points relative to c.

    With w = p - c the quarter discriminant (e.w)^2 - |e|^2 (|w|^2 - r^2) is written as
    |e|^2 r^2 - (e x w)^2 (Lagrange's identity), which keeps its sign right for lines near
    tangency; safe_sqrt gives the double root of a tangent line a finite derivative.
    """
    wx, wy = px - cx, py - cy
    a, b, ew = ex * ex + ey * ey, ex * wx + ey * wy, ex * wy - ey * wx
    meets = jnp.abs(ew) <= (r + tol) * jnp.sqrt(a)  # line distance |e x w| / |e| <= r + tol
    root = safe_sqrt(a * r * r - ew * ew)
    t = jnp.stack([(-b - root) / a, (-b + root) / a], -1)
    dt = (tol / jnp.sqrt(a))[..., None]
    valid = meets[..., None] & (t >= -dt) & (t <= 1 + dt)
    on = jnp.clip(t, 0.0, 1.0)
    return t, valid, wx[..., None] + on * ex[..., None], wy[..., None] + on * ey[..., None]


def _angle(x, y, valid):
    """atan2(y, x) in [-pi, pi], pi where not `valid` (double where: atan2 at the origin has
    no derivative, and a masked entry must not make one NaN)."""
    y, x = jnp.where(valid, y, 0.0), jnp.where(valid, x, 1.0)
    return jnp.where(valid, jnp.arctan2(y, x), jnp.pi)


def _segment_cuts_on_circle(px, py, ex, ey, cx, cy, r, tol):
    """Angles on circle (c, r) of its meeting points with segment p + t e."""
    _, valid, x, y = _segment_circle(px, py, ex, ey, cx, cy, r, tol)
    return _angle(x, y, valid)


def _circle_circle(cx, cy, r1, qx, qy, r2, tol):
    """Angles on circle 1 (c, r1) of its meeting points with circle 2 (q, r2), none for
    concentric circles (identical ones included).  With w = q - c, d = |w|, the chord lies at
    signed distance a = (d^2 + r1^2 - r2^2) / (2 d) from c along w with half-length
    h = sqrt(r1^2 - a^2); the points are c + (a w +- h w_perp) / d, whose angles need no
    division by d."""
    wx, wy = qx - cx, qy - cy
    d2 = wx * wx + wy * wy
    apart = d2 > tol * tol
    d = jnp.sqrt(jnp.where(apart, d2, 1.0))
    meets = apart & (d <= r1 + r2 + tol) & (d >= jnp.abs(r1 - r2) - tol)
    a = (d2 + r1 * r1 - r2 * r2) / (2 * d)
    h = safe_sqrt(r1 * r1 - a * a)
    angles = [_angle(a * wx + s * h * wy, a * wy - s * h * wx, meets) for s in (1, -1)]
    return jnp.stack(angles, -1)


def _pairs(kernel, this, others, tol):
    """`kernel` on every pair: this set's scalars (each (n,)) against the others' ((m,))."""
    n, m = this[0].shape[0], others[0].shape[0]
    rows = [jnp.broadcast_to(v[:, None], (n, m)) for v in this]
    cols = [jnp.broadcast_to(v[None, :], (n, m)) for v in others]
    return kernel(*rows, *cols, tol)


def _xy(v):
    return v[:, 0], v[:, 1]


# ------------------------------------------------------------------ cuts of a set of pieces
def _cuts(pieces, segments: _Segments | None, circles: _Circles | None, tol) -> Array:
    """Sorted cut parameters of every piece of `pieces` where the pieces of another leaf among
    `segments` and `circles` meet it: (n, k) edge parameters in [0, 1] for edges, angles in
    [-pi, pi] for circles (the fixed cut at +-pi only closes the parameter range).  Absent
    cuts, and those of pairs of pieces of one leaf (a simple polygon's edges meet only at
    their shared end points), sit at the range's end, giving empty sub-intervals."""
    if segments is not None:
        others_s = (*_xy(segments.starts), *_xy(segments.ends - segments.starts))
    if circles is not None:
        others_c = (*_xy(circles.centres), circles.radii)
    if isinstance(pieces, _Segments):
        this = (*_xy(pieces.starts), *_xy(pieces.ends - pieces.starts))
        n, dtype = pieces.starts.shape[0], pieces.starts.dtype
        blocks = [jnp.zeros((n, 1), dtype), jnp.ones((n, 1), dtype)]
        end = 1.0
        if segments is not None:
            t = _pairs(_segment_segment, this, others_s, tol)
            same = pieces.leaf[:, None, None] == segments.leaf[None, :, None]
            blocks.append(jnp.where(same, end, t).reshape(n, -1))
        if circles is not None:
            t, valid, _, _ = _pairs(_segment_circle, this, others_c, tol)
            blocks.append(jnp.where(valid, jnp.clip(t, 0.0, 1.0), end).reshape(n, -1))
    else:
        this = (*_xy(pieces.centres), pieces.radii)
        n, dtype = pieces.centres.shape[0], pieces.centres.dtype
        end = jnp.pi
        blocks = [jnp.full((n, 1), -jnp.pi, dtype), jnp.full((n, 1), jnp.pi, dtype)]
        if segments is not None:
            # the segment kernel with the roles swapped (rows: segments), then transposed
            t = _pairs(_segment_cuts_on_circle, others_s, this, tol)
            blocks.append(jnp.swapaxes(t, 0, 1).reshape(n, -1))
        if circles is not None:
            t = _pairs(_circle_circle, this, others_c, tol)
            same = pieces.leaf[:, None, None] == circles.leaf[None, :, None]
            blocks.append(jnp.where(same, end, t).reshape(n, -1))
    return jnp.sort(jnp.concatenate(blocks, axis=1), axis=1)


# ------------------------------------------------------------------ exact sub-interval terms
def _segment_terms(pieces: _Segments, cuts: Array, origin: Array):
    """Midpoints, oriented normals, lengths and area terms of the sub-intervals of edges.

    On the straight piece from A to B, (1/2) integral of (x dy - y dx) = (1/2) A x B (the
    shoelace term); traversed against the edge (direction -1) it changes sign.
    """
    p, e = pieces.starts - origin[None, :], pieces.ends - pieces.starts
    lo, hi = cuts[:, :-1], cuts[:, 1:]
    point = lambda t: p[:, None, :] + t[..., None] * e[:, None, :]  # noqa: E731
    a, b = point(lo), point(hi)
    length = jnp.sqrt(e[:, 0] ** 2 + e[:, 1] ** 2)[:, None]
    sign = pieces.direction[:, None]
    normal = sign * jnp.stack([e[:, 1], -e[:, 0]], -1) / length
    area = 0.5 * sign * (a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    mid = point(0.5 * (lo + hi)) + origin[None, None, :]
    return mid, jnp.broadcast_to(normal[:, None, :], mid.shape), (hi - lo) * length, area


def _arc_terms(pieces: _Circles, cuts: Array, origin: Array):
    """Midpoints, oriented normals, lengths and area terms of the sub-arcs of circles.

    With (x, y) = (X + r cos t, Y + r sin t), (X, Y) the centre relative to the origin,
    x dy - y dx = (r^2 + X r cos t + Y r sin t) dt, so from angle t0 to t1
    (1/2) integral = (1/2) [r^2 (t1 - t0) + X r (sin t1 - sin t0) - Y r (cos t1 - cos t0)],
    with the sign of the traversal (clockwise for a subtracted circle).
    """
    rel = pieces.centres - origin[None, :]
    x, y, r = rel[:, :1], rel[:, 1:], pieces.radii[:, None]
    sign = pieces.direction[:, None]
    lo, hi = cuts[:, :-1], cuts[:, 1:]
    swept = r * r * (hi - lo) + x * r * (jnp.sin(hi) - jnp.sin(lo))
    area = 0.5 * sign * (swept - y * r * (jnp.cos(hi) - jnp.cos(lo)))
    t = 0.5 * (lo + hi)
    radial = jnp.stack([jnp.cos(t), jnp.sin(t)], -1)
    mid = pieces.centres[:, None, :] + r[..., None] * radial
    return mid, sign[..., None] * radial, r * (hi - lo), area


# A polygon with more edges than this is cut in a group of its own, against the other leaves
# only; smaller leaves share one group (one kernel for all of them, whatever their number,
# which keeps compile time flat in the number of leaves), where the pairs of edges within one
# leaf are computed and then masked: 4 pairs per rectangle edge, at most _SHARED per edge of
# a small polygon, never n^2 for a large one.
_SHARED = 16


def planar_measures(geometry) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """Exact (area, perimeter) of a tree for which `is_exact_planar` holds."""
    dtype = geometry.bounds.dtype
    leaves = _world_leaves(geometry, jnp.eye(2, dtype=dtype), jnp.zeros(2, dtype), 1.0, 1.0)
    tol = tolerance(geometry)
    # Green's theorem holds about any origin; the box centre keeps the terms small
    origin = jax.lax.stop_gradient(jnp.mean(geometry.bounds, axis=1))
    edges = [s for s in leaves if isinstance(s, _Segments)]
    small = [s for s in edges if s.leaf.shape[0] <= _SHARED]
    large = [s for s in edges if s.leaf.shape[0] > _SHARED]
    circles = [s for s in leaves if isinstance(s, _Circles)]
    groups = [g for g in (_stack(small), _stack(circles)) if g is not None]
    groups += large
    mids, normals, lengths, areas, owner = [], [], [], [], []
    for group in groups:
        # a shared group (a new, stacked set) meets its own leaves too, pairs within one leaf
        # masked; a large polygon (the leaf's own set) only the others
        partners = [s for s in leaves if s is not group]
        segs = _stack([s for s in partners if isinstance(s, _Segments)])
        circs = _stack([s for s in partners if isinstance(s, _Circles)])
        cuts = _cuts(group, segs, circs, tol)
        terms = _segment_terms if isinstance(group, _Segments) else _arc_terms
        mid, normal, length, area = terms(group, cuts, origin)
        mids.append(mid.reshape(-1, 2))
        normals.append(normal.reshape(-1, 2))
        lengths.append(length.reshape(-1))
        areas.append(area.reshape(-1))
        owner.append(np.repeat(group.leaf, cuts.shape[1] - 1).astype(np.int32))
    x = jax.lax.stop_gradient(jnp.concatenate(mids))
    leaf = jnp.asarray(np.concatenate(owner))
    # the classification carries no gradient: with the parameters stopped too, reverse mode
    # does not differentiate (then discard) the leaves' SDFs at every midpoint
    fixed = jax.lax.stop_gradient(geometry)
    keep, _ = keep_test(fixed, x, jnp.concatenate(normals), leaf, stacked=True)
    keep = jax.lax.stop_gradient(keep)
    areas, lengths = jnp.concatenate(areas), jnp.concatenate(lengths)
    # NaN in a parameter reaches some term but fails every keep test; 0 * (sum of all terms)
    # (0 for finite parameters: masked cuts sit at finite ends) lets it reach the result
    nan = 0.0 * (jnp.sum(areas) + jnp.sum(lengths))
    area = jnp.sum(jnp.where(keep, areas, 0.0)) + nan
    return area, jnp.sum(jnp.where(keep, lengths, 0.0)) + nan


# one compiled program per tree structure (leaves are arrays, so jax.jit's cheap dispatch
# applies); composes with a caller's jit and grad
exact_planar_measures = jax.jit(planar_measures)
