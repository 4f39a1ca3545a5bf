"""Closed-form initial guesses: algebraic circle/sphere fits and PCA boxes and cylinders.

Nonlinear least squares (`fitting.fit_shape`) converges from a guess inside the basin of the
true shape; these give one without iterating.  Each is a fixed sequence of array operations
(means, a small symmetric eigendecomposition, extents), so it is jittable and `jax.vmap`-able
over clouds of equal size, and optional per-point `weights` (e.g. an inlier mask) keep array
shapes static inside RANSAC.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from opifex.geometry import Box, Circle, Cylinder, Posed, Rectangle, Sphere
from opifex.geometry._numerics import eps


def _cloud(points: ArrayLike, dim: int | None, name: str = "points", min_points: int = 1) -> Array:
    """Static checks on a `(n, dim)` cloud (shape only: values may be traced)."""
    x = jnp.asarray(points)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    want = "(n, 2) or (n, 3)" if dim is None else f"(n, {dim})"
    if x.ndim != 2 or (dim is not None and x.shape[1] != dim) or x.shape[1] not in (2, 3):
        raise ValueError(f"{name} must have shape {want}, got shape {tuple(x.shape)}")
    if x.shape[0] < min_points:
        raise ValueError(f"{name} needs at least {min_points} points, got {x.shape[0]}")
    return x


def _weights(weights: ArrayLike | None, x: Array) -> Array:
    if weights is None:
        return jnp.ones(x.shape[0], x.dtype)
    w = jnp.asarray(weights)
    if w.shape != (x.shape[0],):
        raise ValueError(f"weights must have shape ({x.shape[0]},), got shape {tuple(w.shape)}")
    return w.astype(x.dtype)


def taubin_ball(
    x: Float[Array, "n d"], w: Float[Array, " n"]
) -> tuple[Float[Array, " d"], Float[Array, ""]]:
    """Weighted Taubin fit of a circle/sphere: (center, radius) as arrays (no validation).

    The ball |x - c|^2 = r^2 is the zero set of A |x|^2 + B.x + C.  In coordinates centred on
    the weighted mean, with z = |x|^2 and C eliminated through the mean equation
    (C = -A mean(z)), Taubin's fit minimises a^T M a subject to a^T N a = 1 for a = (A, B),
    M the weighted covariance of (z - mean z, x) and N = diag(4 mean z, 1, ..., 1) (the mean
    squared gradient of the implicit function) (Taubin 1991, "Estimation of planar curves,
    surfaces and nonplanar space curves defined by implicit equations", IEEE PAMI 13(11),
    eq. 2.9; Chernov, *Circular and Linear Regression*, 2010, sec. 5.9-5.10).  N is diagonal
    and positive, so the generalised eigenproblem M a = eta N a becomes the ordinary symmetric
    one N^-1/2 M N^-1/2 b = eta b; the smallest eigenvalue's vector gives a.  On exact data
    M a = 0, so the fit is exact.  Then c = mean - B / (2A), r^2 = |B|^2 / (4 A^2) + mean z.
    """
    dtype = x.dtype
    wsum = jnp.maximum(jnp.sum(w), eps(dtype))
    mean = jnp.sum(w[:, None] * x, axis=0) / wsum
    u = x - mean[None, :]
    # scale to unit RMS radius so the 4 x 4 eigenproblem is well conditioned for any units
    scale = jnp.sqrt(jnp.maximum(jnp.sum(w * jnp.sum(u * u, axis=1)) / wsum, eps(dtype) ** 2))
    u = u / scale
    z = jnp.sum(u * u, axis=1)
    zbar = jnp.sum(w * z) / wsum
    feats = jnp.concatenate([(z - zbar)[:, None], u], axis=1)
    m = (feats * w[:, None]).T @ feats / wsum
    ninv = jnp.concatenate([jnp.reshape(1 / jnp.sqrt(4 * zbar), (1,)), jnp.ones(x.shape[1], dtype)])
    _, vecs = jnp.linalg.eigh(m * ninv[:, None] * ninv[None, :])
    a = vecs[:, 0] * ninv
    big_a, b = a[0], a[1:]
    # A -> 0 is a line/plane (infinite ball): keep it finite so callers can reject it by size
    big_a = jnp.where(jnp.abs(big_a) > eps(dtype), big_a, eps(dtype))
    center_local = -b / (2 * big_a)
    radius = jnp.sqrt(jnp.sum(center_local * center_local) + zbar)
    return mean + scale * center_local, scale * radius


def fit_circle_algebraic(
    points: Float[ArrayLike, "n 2"], weights: Float[ArrayLike, " n"] | None = None
) -> Circle:
    """Closed-form (Taubin) circle through 2D points: a starting guess for `fit_shape`.

    Args:
        points: `(n, 2)` points near a circle, n >= 3 (not all collinear).
        weights: optional `(n,)` non-negative weights (a 0/1 inlier mask keeps shapes static).

    Returns:
        A `Circle`.  Exact on noise-free data; nearly unbiased on noisy arcs (unlike Kasa's fit,
        which shrinks the radius on short arcs).  Reference: Taubin (1991), eq. 2.9; Chernov
        (2010), sec. 5.10.  Jittable; `jax.vmap` it over a batch of equally sized clouds.
    """
    x = _cloud(points, 2, min_points=3)
    center, radius = taubin_ball(x, _weights(weights, x))
    return Circle(center=center, radius=radius)


def fit_sphere_algebraic(
    points: Float[ArrayLike, "n 3"], weights: Float[ArrayLike, " n"] | None = None
) -> Sphere:
    """Closed-form (Taubin) sphere through 3D points: a starting guess for `fit_shape`.

    Args:
        points: `(n, 3)` points near a sphere, n >= 4 (not all coplanar).
        weights: optional `(n,)` non-negative weights.

    Returns:
        A `Sphere` (Taubin 1991, eq. 2.9, in 3D).  Jittable and vmappable.
    """
    x = _cloud(points, 3, min_points=4)
    center, radius = taubin_ball(x, _weights(weights, x))
    return Sphere(center=center, radius=radius)


def _principal_frame(
    x: Float[Array, "n d"], w: Float[Array, " n"]
) -> tuple[Float[Array, " d"], Float[Array, "d d"]]:
    """Weighted mean and principal axes (columns, by decreasing variance, det +1)."""
    wsum = jnp.maximum(jnp.sum(w), eps(x.dtype))
    mean = jnp.sum(w[:, None] * x, axis=0) / wsum
    u = x - mean[None, :]
    cov = (u * w[:, None]).T @ u / wsum
    _, vecs = jnp.linalg.eigh(cov)
    axes = vecs[:, ::-1]
    # a reflection is not a pose: flip the last axis when the eigenbasis is left-handed
    flip = jnp.where(jnp.linalg.det(axes) < 0, -1.0, 1.0).astype(x.dtype)
    axes = axes.at[:, -1].multiply(flip)
    return mean, axes


def init_box(
    points: Float[ArrayLike, "n dim"], weights: Float[ArrayLike, " n"] | None = None
) -> Posed:
    """PCA box: a posed `Rectangle` (2D) or `Box` (3D) around boundary samples.

    The principal axes of the samples' covariance (Pearson 1901; Jolliffe, *Principal
    Component Analysis*, 2002, ch. 1) give the box's orientation, the min/max of the
    projections on them its extents and center.  The inner shape is centred at the origin and
    the pose carries the center, so when fitting the result pass
    `constraints=[Fixed(lambda g: g.shape.center)]` (otherwise center and translation are one
    undetermined combination).  Axes are ordered by decreasing variance (so for a rectangle
    `width >= height` along the first axis) and form a proper rotation.

    Args:
        points: `(n, 2)` or `(n, 3)` boundary samples, n >= dim + 1.
        weights: optional `(n,)` weights; zero-weight points are ignored for the axes but not
            for the extents (which use all points), so pass only the box's points.

    Returns:
        `Posed(Rectangle | Box, rotation, translation)`.  A square (or cube) has an isotropic
        covariance: its axes are then arbitrary and the box is only an enclosing guess.
    """
    x = _cloud(points, None, min_points=3)
    d = x.shape[1]
    mean, axes = _principal_frame(x, _weights(weights, x))
    local = (x - mean[None, :]) @ axes
    lo, hi = jnp.min(local, axis=0), jnp.max(local, axis=0)
    size = jnp.maximum(hi - lo, eps(x.dtype))
    translation = mean + axes @ (0.5 * (lo + hi))
    zero = jnp.zeros(d, x.dtype)
    inner = (
        Rectangle(center=zero, width=size[0], height=size[1])
        if d == 2
        else Box(center=zero, size=size)
    )
    return Posed(inner, axes, translation)


def init_cylinder(
    points: Float[ArrayLike, "n 3"], weights: Float[ArrayLike, " n"] | None = None
) -> Cylinder:
    """PCA cylinder: axis, center, radius and height from boundary samples (caps optional).

    A tall cylinder's axis is its largest-variance principal direction, a squat one's the
    smallest, so each of the three principal axes is tried: the height is the extent of the
    projections on it, the radius the largest distance from the axis through the mid-range
    center, and the candidate with the smallest mean |SDF| on the points is returned
    (principal axes as in `init_box`).

    Args:
        points: `(n, 3)` samples of the cylinder's surface, n >= 4.
        weights: optional `(n,)` weights for the principal axes.

    Returns:
        A `Cylinder`.  Noise widens the radius and height by about the noise amplitude (the
        extremes are used): refine with `fit_shape`.
    """
    x = _cloud(points, 3, min_points=4)
    mean, axes = _principal_frame(x, _weights(weights, x))

    def candidate(u):
        t = (x - mean[None, :]) @ u
        lo, hi = jnp.min(t), jnp.max(t)
        center = mean + 0.5 * (lo + hi) * u
        rel = x - center[None, :]
        radial = rel - (rel @ u)[:, None] * u[None, :]
        radius = jnp.sqrt(jnp.max(jnp.sum(radial * radial, axis=1)))
        height = jnp.maximum(hi - lo, eps(x.dtype))
        return center, jnp.maximum(radius, eps(x.dtype)), height

    cands = [candidate(axes[:, i]) for i in range(3)]
    scores = jnp.stack(
        [
            jnp.mean(jnp.abs(Cylinder(center=c, radius=r, height=h, axis=axes[:, i]).distance(x)))
            for i, (c, r, h) in enumerate(cands)
        ]
    )
    best = jnp.argmin(scores)
    pick = jax.tree_util.tree_map(lambda *v: jnp.stack(v)[best], *cands)
    return Cylinder(center=pick[0], radius=pick[1], height=pick[2], axis=axes[:, best])


__all__ = [
    "fit_circle_algebraic",
    "fit_sphere_algebraic",
    "init_box",
    "init_cylinder",
]
