"""Simple polygons of any orientation, with the exact signed distance."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractPrimitive, piece_choice
from .._numerics import _UNROLL, safe_div, safe_norm, safe_normalize, vsum
from .._validation import finite, is_traced
from ..sampling import bounding_box_interior

# Static error bound of the float64 orientation determinant (Shewchuk, "Adaptive precision
# floating-point arithmetic and fast robust geometric predicates", DCG 18, 1997, ccwerrboundA
# = (3 + 16 eps) eps with eps = 2^-53): where |det| exceeds it times |left| + |right| the sign
# is certain.  Below it the three points are treated as collinear, and the point is then
# refused if it lies within the other edge's extent: a vertex within round-off of another
# edge is refused rather than judged by a round-off sign.  Exactly collinear inputs (axis-
# aligned outlines, integer coordinates) are decided exactly.
_EPS = 2.0**-53
_ORIENT_ERR = (3.0 + 16.0 * _EPS) * _EPS
# pairs of edges tested at once: bounds the temporaries to a few tens of MB for any n
_PAIR_BLOCK = 1 << 20


def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Sign of the cross product (b - a) x (c - a): +1 left turn, -1 right turn, 0 collinear
    or undecidable in float64 (see `_ORIENT_ERR`); vectorised over leading axes."""
    left = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
    right = (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    det = left - right
    certain = np.abs(det) > _ORIENT_ERR * (np.abs(left) + np.abs(right))
    return np.where(certain, np.sign(det), 0.0)


def _within(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Whether r, taken to be on the line through p-q, lies on the closed segment: its
    coordinate on the axis along which p-q is longest lies between theirs (for exactly
    collinear points the same as the bounding-box test, and for points judged collinear
    within round-off not fooled by a segment's bounding box being thinner than the
    round-off)."""
    k = np.argmax(np.abs(q - p), axis=-1)[..., None]
    p, q, r = (np.take_along_axis(z, k, axis=-1)[..., 0] for z in (p, q, r))
    return (np.minimum(p, q) <= r) & (r <= np.maximum(p, q))


def _overlap(p: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Length of the common part of collinear segments p-q and r-s (vectorised), measured
    along the axis on which p-q is longest; 0 or less when they share at most a point."""
    k = np.argmax(np.abs(q - p), axis=-1)[..., None]
    p, q, r, s = (np.take_along_axis(z, k, axis=-1)[..., 0] for z in (p, q, r, s))
    return np.minimum(np.maximum(p, q), np.maximum(r, s)) - np.maximum(
        np.minimum(p, q), np.minimum(r, s)
    )


def _edge(i: int, n: int) -> str:
    return f"edge {i} (v{i}-v{(i + 1) % n})"


def _check_simple(v: np.ndarray) -> None:
    """Refuse vertices `(n, 2)` (finite float64) that do not describe a simple polygon.

    Host-side, O(n^2) over edge pairs in vectorised blocks.  Two edges that are not adjacent
    must not meet at all: refused are proper crossings (each edge's endpoints strictly on
    opposite sides of the other), a vertex on another edge (which includes collinear overlaps
    and non-adjacent edges sharing an endpoint); collinear edges with a gap between them are
    fine (U, T, E and staircase outlines).  Adjacent edges share one vertex and may only meet
    again by folding back along their common line; consecutive collinear edges that go on in
    the same direction are fine.  Cormen et al., "Introduction to Algorithms", sec. 33.1
    (SEGMENTS-INTERSECT), with the degenerate cases kept apart to name them.
    """
    n = len(v)
    a, b = v, np.roll(v, -1, axis=0)
    e = b - a
    zero = np.flatnonzero(np.all(e == 0, axis=1))
    if zero.size:
        raise ValueError(
            f"Polygon vertices must not repeat consecutively (zero-length {_edge(int(zero[0]), n)})"
        )
    far = int(np.argmax(np.sum((v - v[0]) ** 2, axis=1)))
    if np.all(_orient(v[0], v[far], v) == 0):
        raise ValueError("Polygon vertices must not all be collinear (zero-area polygon)")
    prefix = "Polygon vertices must describe a simple polygon: "
    # adjacent edges i, i + 1: a fold-back is a turn of exactly 180 degrees
    c = np.roll(v, -2, axis=0)
    e_next = np.roll(e, -1, axis=0)
    back = (_orient(a, b, c) == 0) & (np.sum(e * e_next, axis=1) < 0)
    if back.any():
        i = int(np.flatnonzero(back)[0])
        raise ValueError(prefix + f"{_edge(i, n)} folds back onto {_edge((i + 1) % n, n)}")
    # non-adjacent pairs i < j, j >= i + 2, without (0, n - 1), in row blocks of about
    # _PAIR_BLOCK pairs.  An overlap always comes with a vertex on the other edge too, so the
    # first block with an offending pair reports its first crossing, else its first overlap,
    # else its first touching vertex: the most specific description.
    rows = max(1, _PAIR_BLOCK // n)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    for start in range(0, n - 2, rows):
        i = np.arange(start, min(start + rows, n - 2))[:, None]
        j = np.arange(start + 2, n)[None, :]
        pair = (j >= i + 2) & ~((i == 0) & (j == n - 1))
        # edges can only meet if their closed bounding boxes do (cheap, and rare for edges
        # that are far apart), so the orientation tests run on those pairs only
        pair &= np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=-1)
        i, j = np.broadcast_to(i, pair.shape)[pair], np.broadcast_to(j, pair.shape)[pair]
        p, q, r, s = a[i], b[i], a[j], b[j]
        o1, o2, o3, o4 = _orient(p, q, r), _orient(p, q, s), _orient(r, s, p), _orient(r, s, q)
        crosses = (o1 * o2 < 0) & (o3 * o4 < 0)
        # which endpoint lies on the other edge: r or s on edge i, p or q on edge j
        on = np.stack(
            [
                (o1 == 0) & _within(p, q, r),
                (o2 == 0) & _within(p, q, s),
                (o3 == 0) & _within(r, s, p),
                (o4 == 0) & _within(r, s, q),
            ],
            axis=-1,
        )
        overlaps = (o1 == 0) & (o2 == 0) & (_overlap(p, q, r, s) > 0)
        touches = on.any(axis=-1)
        if not touches.any() and not crosses.any():
            continue
        hit = crosses if crosses.any() else overlaps if overlaps.any() else touches
        k = int(np.flatnonzero(hit)[0])
        ei, ej = _edge(int(i[k]), n), _edge(int(j[k]), n)
        if crosses[k]:
            raise ValueError(prefix + f"{ei} crosses {ej}")
        if overlaps[k]:
            raise ValueError(prefix + f"{ei} overlaps {ej} (collinear)")
        which = int(np.argmax(on[k]))
        vertex = (int(j[k]), (int(j[k]) + 1) % n, int(i[k]), (int(i[k]) + 1) % n)[which]
        raise ValueError(prefix + f"vertex v{vertex} lies on {ei if which < 2 else ej}")


def _value_at_min(keys: Array, values: Array) -> Array:
    """values[argmin(keys)] over the last axis, unrolled for short axes (see `vsum`)."""
    n = keys.shape[-1]
    if n > _UNROLL:
        return jnp.take_along_axis(values, jnp.argmin(keys, -1)[..., None], -1)[..., 0]
    best_key, best = keys[..., 0], values[..., 0]
    for i in range(1, n):
        better = keys[..., i] < best_key
        best_key = jnp.where(better, keys[..., i], best_key)
        best = jnp.where(better, values[..., i], best)
    return best


@jax.custom_jvp
def _one_sided_at_vertex(d: Array, linear: Array, at_vertex: Array) -> Array:
    """`d`, whose derivative is that of `linear` where `at_vertex` and that of `d` elsewhere.

    The value is `d` bit for bit everywhere, and so is the derivative off the vertices: a
    custom JVP rather than `where(at_vertex, linear, d)`, whose value at a vertex could differ
    from `d` in the sign of zero, and rather than adding `linear - stop_gradient(linear)`,
    which would add to (not replace) the derivative of `d`."""
    return d


@_one_sided_at_vertex.defjvp
def _one_sided_at_vertex_jvp(primals, tangents):
    d, _, at_vertex = primals
    dd, dlinear, _ = tangents
    return d, jnp.where(at_vertex, dlinear, dd)


class Polygon(AbstractPrimitive):
    """Simple polygon through `vertices` (shape `(n, 2)`, n >= 3, either orientation).

    SDF: the distance to the nearest edge with the sign of the crossing-number test
    (Quilez, "2D distance functions", polygon); exact for simple polygons.  At a vertex the
    distance to the nearest point |x - v| has no gradient (a cone tip), so there the gradient
    is the one-sided convention the other primitives' corners follow: the normalised bisector
    of the two edges' outward normals, outward at convex and reflex vertices alike.  Anywhere
    else value and gradient are those of the exact SDF.

    Construction refuses vertices that are not finite, repeat consecutively, are all collinear
    or do not describe a simple polygon (crossing, touching or overlapping edges, named in the
    error); collinear edges with a gap between them are fine.  Traced vertices skip this host
    check.
    """

    vertices: Float[Array, "n 2"] = eqx.field(converter=finite("vertices"))

    def __check_init__(self):
        shape = jnp.shape(self.vertices)
        if len(shape) != 2 or shape[1] != 2 or shape[0] < 3:
            raise ValueError(
                f"Polygon vertices must have shape (n, 2) with n >= 3, got shape {tuple(shape)}"
            )
        if not is_traced(self.vertices):
            v = np.asarray(self.vertices, dtype=np.float64)
            if not np.all(np.isfinite(v)):
                raise ValueError("Polygon vertices must be finite")
            _check_simple(v)

    @property
    def dim(self) -> int:
        return 2

    @property
    def bounds(self) -> Float[Array, "2 2"]:
        return jnp.stack([self.vertices.min(0), self.vertices.max(0)], -1)

    @property
    def signed_area(self) -> Float[Array, ""]:
        """Shoelace area: positive for counter-clockwise vertices, negative for clockwise."""
        v, w = self.vertices, jnp.roll(self.vertices, -1, axis=0)
        return 0.5 * jnp.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1])

    @property
    def measure(self) -> Float[Array, ""]:
        return jnp.abs(self.signed_area)

    def _edges(self):
        return self.vertices, jnp.roll(self.vertices, -1, axis=0) - self.vertices

    @property
    def boundary_measure(self) -> Float[Array, ""]:
        return jnp.sum(safe_norm(self._edges()[1]))

    def _sdf(self, x):
        v, e = self._edges()
        w = x[None, :] - v
        t_raw = safe_div(vsum(w * e), vsum(e * e))
        t = jnp.clip(t_raw, 0.0, 1.0)
        dists = safe_norm(w - e * t[:, None])
        # crossing number of a ray from x in +x direction, counted with half-open edges.  The
        # half-open rule needs the next vertex itself: v + e rounds (v + (w - v) != w), and
        # then a ray through a vertex was counted on both edges there or on neither
        nxt = jnp.roll(v, -1, axis=0)
        up = (v[:, 1] <= x[1]) & (nxt[:, 1] > x[1])
        down = (v[:, 1] > x[1]) & (nxt[:, 1] <= x[1])
        cross = e[:, 0] * w[:, 1] - e[:, 1] * w[:, 0]
        crossings = vsum(((up & (cross > 0)) | (down & (cross < 0))).astype(jnp.int32))
        sign = jnp.where(crossings % 2 == 1, -1.0, 1.0).astype(dists.dtype)
        # When the nearest boundary point is inside an edge, the side of that edge decides
        # inside/outside; the signed line distance is then exact and smooth across the
        # boundary, so normals at boundary points are right even at round-off distances.
        by_line = -jnp.sign(self.signed_area) * cross / safe_norm(e)
        interior = (t_raw > 0) & (t_raw < 1)
        d = _value_at_min(dists, jnp.where(interior, by_line, sign * dists))
        # At a vertex (|x - v|^2 below `safe_norm`'s threshold, exactly where the distance to
        # the nearest point has the zero gradient of `safe_norm`) the derivative is that of the
        # one-sided linearisation d ~ b . (x - v), b the vertex's normal bisector (it depends on
        # the polygon only, so vmap over points computes it once).  b is left differentiable:
        # it adds nothing to first derivatives (its factor x - v is 0 there) but makes the
        # normal at a vertex follow the vertices in second derivatives.
        at = vsum(w * w) <= jnp.finfo(w.dtype).tiny
        linear = vsum(jnp.where(at, vsum(self._vertex_bisectors() * w), 0.0))
        return _one_sided_at_vertex(d, linear, vsum(at.astype(jnp.int32)) > 0)

    def _vertex_bisectors(self) -> Float[Array, "n 2"]:
        """Unit bisector of the outward normals of the two edges at each vertex (for a simple
        polygon the directions between the two normals are the outward cone of a convex
        vertex and the outside wedge of a reflex one, so the bisector points out of both)."""
        _, e = self._edges()
        orientation = jnp.sign(self.signed_area)
        normals = orientation * safe_div(jnp.stack([e[:, 1], -e[:, 0]], -1), safe_norm(e)[:, None])
        return safe_normalize(normals + jnp.roll(normals, 1, axis=0))

    def _boundary_point(self, key: PRNGKeyArray):
        # Edge chosen with stopped-gradient probabilities and an independent position along
        # it: a continuous arc-length map would let points slide across vertices as they move,
        # where the normal jumps, biasing gradients of normal-dependent boundary integrals.
        v, e = self._edges()
        lengths = safe_norm(e)
        k_edge, k_pos = jax.random.split(key)
        i, weight = piece_choice(jax.random.uniform(k_edge, (), v.dtype), lengths)
        point = v[i] + jax.random.uniform(k_pos, (), v.dtype) * e[i]
        orientation = jnp.sign(self.signed_area)
        normal = orientation * jnp.stack([e[i, 1], -e[i, 0]]) / lengths[i]
        return point, normal, weight

    def _sample_interior(self, n: int, key: PRNGKeyArray):
        return bounding_box_interior(self, n, key)
