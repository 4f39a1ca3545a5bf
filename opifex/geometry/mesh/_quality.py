"""Per-triangle quality: minimum angle, radius ratio, edge-length ratio; and their summary."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._numerics import as_float_array, safe_div, safe_norm


class TriangleQuality(NamedTuple):
    """Quality measures of each triangle (shape `(...)` for triangles `(..., 3, 2)`).

    Attributes:
        min_angle: smallest interior angle, degrees (60 for equilateral).
        radius_ratio: `2 r_in / r_circ` in [0, 1] (1 for equilateral, 0 when degenerate).
        edge_ratio: longest over shortest edge (1 for equilateral; inf when an edge is 0).
        area: signed area (positive for counter-clockwise vertices).
    """

    min_angle: Float[Array, "..."]
    radius_ratio: Float[Array, "..."]
    edge_ratio: Float[Array, "..."]
    area: Float[Array, "..."]


def _cross(u: Array, v: Array) -> Array:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _quality_one(tri: Float[Array, "3 2"]) -> tuple[Array, Array, Array, Array]:
    a, b, c = tri[0], tri[1], tri[2]
    area = 0.5 * _cross(b - a, c - a)
    # edges opposite each vertex
    la, lb, lc = safe_norm(c - b), safe_norm(a - c), safe_norm(b - a)

    def angle(u, v):
        # atan2(|u x v|, u . v) is accurate for all angles, unlike arccos near 0 and pi; the
        # double where keeps the derivative finite for a zero-length edge (atan2(0, 0))
        y, x = jnp.abs(_cross(u, v)), u[0] * v[0] + u[1] * v[1]
        ok = (y != 0) | (x != 0)
        return jnp.where(ok, jnp.arctan2(jnp.where(ok, y, 1.0), jnp.where(ok, x, 1.0)), 0.0)

    angles = jnp.stack([angle(b - a, c - a), angle(c - b, a - b), angle(a - c, b - c)])
    s = 0.5 * (la + lb + lc)
    # 2 r / R = 8 (s - a)(s - b)(s - c) / (a b c), from r = A / s, R = a b c / (4 A) and Heron's
    # A^2 = s (s - a)(s - b)(s - c) (Shewchuk, "What is a good linear finite element?", 2002,
    # table 1); clamped at 0 against rounding for degenerate triangles
    num = 8.0 * jnp.maximum(s - la, 0.0) * jnp.maximum(s - lb, 0.0) * jnp.maximum(s - lc, 0.0)
    ratio = safe_div(num, la * lb * lc)
    lmin = jnp.minimum(jnp.minimum(la, lb), lc)
    lmax = jnp.maximum(jnp.maximum(la, lb), lc)
    edge_ratio = jnp.where(lmin > 0, lmax / jnp.where(lmin > 0, lmin, 1.0), jnp.inf)
    return jnp.rad2deg(jnp.min(angles)), ratio, edge_ratio, area


@jax.jit
def _quality(tris: Array) -> TriangleQuality:
    flat = tris.reshape(-1, 3, 2)
    out = jax.vmap(_quality_one)(flat)
    return TriangleQuality(*(o.reshape(tris.shape[:-2]) for o in out))


def triangle_quality(
    vertices: Float[ArrayLike, "... 3 2"],
    triangles: Int[ArrayLike, "m 3"] | None = None,
) -> TriangleQuality:
    """Quality of triangles given as vertex coordinates `(..., 3, 2)`, or as `points (n, 2)`
    plus `triangles (m, 3)` indices.

    Jittable, vmappable and differentiable (finite gradients for degenerate triangles), so a
    smooth quality score can be optimised.

    Returns:
        `TriangleQuality` of shape `(...)` (or `(m,)`).
    """
    v = as_float_array(vertices)
    if triangles is not None:
        t = jnp.asarray(triangles)
        if v.ndim != 2 or v.shape[1] != 2:
            raise ValueError(f"points must have shape (n, 2), got {v.shape}")
        if t.ndim != 2 or t.shape[1] != 3 or not jnp.issubdtype(t.dtype, jnp.integer):
            raise ValueError(f"triangles must be integer of shape (m, 3), got {t.shape} {t.dtype}")
        v = v[t]
    if v.ndim < 2 or v.shape[-2:] != (3, 2):
        raise ValueError(f"vertices must have shape (..., 3, 2), got {v.shape}")
    return _quality(v)


def summarize_quality(quality: TriangleQuality) -> dict[str, float]:
    """Host-side summary: min and mean of the minimum angle and radius ratio, max and mean
    edge ratio, and the number of triangles."""
    ang, rr, er = (np.asarray(q).ravel() for q in quality[:3])
    return {
        "n_triangles": int(ang.size),
        "min_angle_min": float(ang.min()),
        "min_angle_mean": float(ang.mean()),
        "radius_ratio_min": float(rr.min()),
        "radius_ratio_mean": float(rr.mean()),
        "edge_ratio_max": float(er.max()),
        "edge_ratio_mean": float(er.mean()),
    }
