"""Simple polygons of any orientation, with the exact signed distance."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from .._base import AbstractPrimitive, piece_choice
from .._numerics import _UNROLL, as_float_array, safe_div, safe_norm, vsum
from .._validation import is_traced
from ..sampling import bounding_box_interior


def _segments_cross(p, q, r, s) -> np.ndarray:
    """Whether closed segments p-q and r-s intersect (vectorised over leading axes)."""

    def orient(a, b, c):
        return np.sign(
            (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
            - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
        )

    o1, o2, o3, o4 = orient(p, q, r), orient(p, q, s), orient(r, s, p), orient(r, s, q)
    return (o1 * o2 <= 0) & (o3 * o4 <= 0)


def _check_simple(v: np.ndarray) -> None:
    n = len(v)
    a, b = v, np.roll(v, -1, axis=0)
    lengths = np.linalg.norm(b - a, axis=1)
    if np.any(lengths == 0):
        raise ValueError("Polygon vertices must not repeat consecutively (zero-length edge)")
    i, j = np.triu_indices(n, k=2)
    nonadjacent = ~((i == 0) & (j == n - 1))
    i, j = i[nonadjacent], j[nonadjacent]
    if np.any(_segments_cross(a[i], b[i], a[j], b[j])):
        raise ValueError("Polygon vertices must describe a simple polygon (edges intersect)")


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


class Polygon(AbstractPrimitive):
    """Simple polygon through `vertices` (shape `(n, 2)`, n >= 3, either orientation).

    SDF: the distance to the nearest edge with the sign of the crossing-number test
    (Quilez, "2D distance functions", polygon); exact for simple polygons.
    """

    vertices: Float[Array, "n 2"] = eqx.field(converter=as_float_array)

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
        # crossing number of a ray from x in +x direction, counted with half-open edges
        nxt = v + e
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
        return _value_at_min(dists, jnp.where(interior, by_line, sign * dists))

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
