"""Projection onto the zero level set and detection of sharp boundary corners from an SDF."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._base import AbstractGeometry
from .._numerics import safe_div, safe_normalize
from ._padding import bucket


def sdf_and_gradient(geometry: AbstractGeometry, x: Float[Array, "n 2"]) -> tuple[Array, Array]:
    """Signed distance and its gradient at points `(n, d)` (traceable)."""
    return jax.vmap(jax.value_and_grad(lambda q: geometry.distance(q)))(x)


def project_step(geometry: AbstractGeometry, x: Float[Array, "n d"]) -> Array:
    """One Newton step onto the zero level set, x - d grad / |grad|^2 (exact in one step
    for an exact SDF away from its ridges; Persson & Strang, SIAM Review 46(2), 2004,
    sec. 3, "p = p - d * grad d")."""
    d, g = sdf_and_gradient(geometry, x)
    gg = jnp.sum(g * g, axis=-1)
    return x - (safe_div(d, gg))[:, None] * g


@functools.partial(jax.jit, static_argnums=2)
def project_to_boundary(geometry: AbstractGeometry, x: Array, steps: int = 6) -> Array:
    """`steps` Newton steps onto the boundary (more than one for CSG bounds outside)."""
    return jax.lax.fori_loop(0, steps, lambda _, y: project_step(geometry, y), x)


def _project_with_normals(geometry: AbstractGeometry, x: Array, steps: int = 8):
    """`steps` Newton steps onto the boundary, then the SDF and unit normal at the result.

    One loop of `steps + 1` SDF-and-gradient evaluations whose last step is not taken: the
    value and gradient are traced (and compiled) once, not once for the projection and once
    more for the normals."""

    def body(k, state):
        y, _, _ = state
        d, g = sdf_and_gradient(geometry, y)
        step = jnp.where(k < steps, safe_div(d, jnp.sum(g * g, axis=-1)), 0.0)
        return y - step[:, None] * g, d, safe_normalize(g)

    zero = jnp.zeros(x.shape[0], x.dtype)
    return jax.lax.fori_loop(0, steps + 1, body, (x, zero, jnp.zeros_like(x)))


def _tangent_intersection(a: Array, b: Array, na: Array, nb: Array, fallback: Array) -> Array:
    """Intersection of the tangent lines na . x = na . a and nb . x = nb . b (Cramer's rule);
    nearly parallel lines (|det| <= 1e-6) give `fallback`."""
    det = na[:, 0] * nb[:, 1] - na[:, 1] * nb[:, 0]
    ra, rb = jnp.sum(na * a, -1), jnp.sum(nb * b, -1)
    ok = jnp.abs(det) > 1e-6
    safe = jnp.where(ok, det, 1.0)
    x0 = (ra * nb[:, 1] - rb * na[:, 1]) / safe
    x1 = (na[:, 0] * rb - nb[:, 0] * ra) / safe
    return jnp.where(ok[:, None], jnp.stack([x0, x1], -1), fallback)


@functools.partial(jax.jit, static_argnums=2)
def _near_boundary_grid(geometry: AbstractGeometry, box: Array, res: tuple[int, ...], band):
    """Nodes of the `res` grid over `box` and whether they lie within `band` of the boundary
    (one compile per grid shape: `band` is traced)."""
    axes = [jnp.linspace(box[i, 0], box[i, 1], r) for i, r in enumerate(res)]
    grid = jnp.stack([g.ravel() for g in jnp.meshgrid(*axes, indexing="ij")], axis=-1)
    return grid, jnp.abs(geometry.distance(grid)) < band


@jax.jit
def _corner_scan(
    geometry: AbstractGeometry, x: Array, valid: Array, spacing: Array, cos_thr: Array
) -> tuple[Array, Array]:
    """Project padded grid nodes onto the boundary, then estimate and re-project corners at
    the three scales s = spacing / 2, / 8, / 32, masking (not dropping) the candidates whose
    turn fades.

    At each scale, from a boundary point c with tangent t, the points c +- s t are projected
    back, the cosine of the angle between their normals is the turn, and the intersection of
    their tangent lines is the new estimate, projected again.  All seven projections (the
    first, then two per scale) run as the same `scan` step on a `(2 cap, 2)` array -- the
    sides in one step, the estimate (twice) in the next -- so the SDF and its gradient are
    compiled once.  Every step acts on each candidate alone, so masking gives the numbers of
    the host-side compaction it replaced, with one static shape and the scale traced.
    """
    cap = x.shape[0]
    scales = spacing * jnp.asarray([0.5, 0.125, 0.03125], x.dtype)

    def half_step(carry, j):
        c, nc, dc, est, keep = carry
        sides = j % 2 == 1  # odd steps project c +- s t, even ones the current estimate
        s = scales[jnp.maximum(j - 1, 0) // 2]
        t = jnp.stack([-nc[:, 1], nc[:, 0]], axis=-1)
        inp = jnp.where(sides, jnp.concatenate([c + s * t, c - s * t]), jnp.concatenate([est, est]))
        y, d, n = _project_with_normals(geometry, inp)
        a, b, na, nb = y[:cap], y[cap:], n[:cap], n[cap:]
        turned = jnp.sum(na * nb, axis=-1) < cos_thr
        est = jnp.where(sides, _tangent_intersection(a, b, na, nb, c), est)
        keep = jnp.where(sides, keep & turned, keep)
        c, nc, dc = (jnp.where(sides, old, new) for old, new in ((c, a), (nc, na), (dc, d[:cap])))
        return (c, nc, dc, est, keep), None

    init = (x, jnp.zeros_like(x), jnp.zeros(cap, x.dtype), x, valid)
    (c, _, dc, _, keep), _ = jax.lax.scan(half_step, init, jnp.arange(7))
    return c, keep & (jnp.abs(dc) < 1e-3 * spacing)


def find_corners(
    geometry: AbstractGeometry, spacing: float, angle_threshold: float = 20.0
) -> Float[Array, "k 2"]:
    """Sharp corners of a 2D boundary, found from the SDF alone (host-side driver).

    Boundary points are obtained by projecting the nodes of a `spacing / 2` grid that lie
    within `spacing` of the boundary.  At each, the normals a distance `s` either side along
    the boundary are compared; where they turn by more than `angle_threshold` degrees the
    corner is estimated as the intersection of the two tangent lines and refined twice at
    `s / 4` and `s / 16` (s = spacing / 2).  A candidate is kept only if the turn persists
    at the finest scale (a smooth curve of radius R turns by 2 s / R, which vanishes as s
    shrinks; a corner does not), then duplicates within `spacing` are merged.

    Args:
        geometry: a 2D geometry.
        spacing: the mesh size the corners are needed for.
        angle_threshold: smallest turning angle (degrees) that counts as a corner.

    Returns:
        `(k, 2)` corner points (k may be 0).
    """
    if geometry.dim != 2:
        raise ValueError(f"find_corners needs a 2D geometry, got {geometry.dim}D")
    if not spacing > 0:
        raise ValueError(f"spacing must be positive, got {spacing!r}")
    b = np.asarray(geometry.bounds, np.float64)
    dtype = geometry.bounds.dtype
    step = 0.5 * spacing
    box = np.stack([b[:, 0] - spacing, b[:, 1] + spacing], -1)
    res = tuple(max(int(np.ceil((hi - lo) / step)) + 1, 2) for lo, hi in box)
    sp = jnp.asarray(spacing, dtype)
    grid, near = _near_boundary_grid(geometry, jnp.asarray(box, dtype), res, sp)
    idx = np.flatnonzero(np.asarray(near))
    # padded to a power of two so that geometries of one structure share the compiled scan
    cap = bucket(idx.size)
    x = np.zeros((cap, 2), np.dtype(dtype))
    x[: idx.size] = np.asarray(grid)[idx]
    cos_thr = jnp.asarray(np.cos(np.deg2rad(angle_threshold)), dtype)
    cand, keep = _corner_scan(
        geometry, jnp.asarray(x), jnp.asarray(np.arange(cap) < idx.size), sp, cos_thr
    )
    cand_np = np.asarray(cand, np.float64)[np.asarray(keep)]
    kept: list[np.ndarray] = []
    for c in cand_np:
        if all(np.linalg.norm(c - k) > spacing for k in kept):
            kept.append(c)
    return jnp.asarray(np.asarray(kept).reshape(-1, 2), dtype)
