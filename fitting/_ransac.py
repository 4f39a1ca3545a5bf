"""`ransac_primitives`: detect several circles / spheres in one cloud, then refine each.

Each round (one jitted call, shapes static, reused for every round and every call of the same
sizes):

1. `n_hypotheses` minimal samples (d + 1 points: 3 for a circle, 4 for a sphere) are drawn
   from the points not yet claimed, by inverse-CDF sampling on the running count of active
   points (O(H log n), no n-sized random draw per hypothesis);
2. each gives the ball through its points in closed form (the circumcenter solves the
   perpendicular-bisector equations 2 (p_i - p_0) . (c - p_0) = |p_i - p_0|^2);
3. all hypotheses are scored in one vmapped reduction, n_hypotheses x n_score inlier counts on
   a random subset of the active points (preemptive scoring: Nister 2005, "Preemptive RANSAC
   for live structure and motion estimation", MVA 16(5)); the test | |x - c| - r | < t is
   written on squared distances, (r - t)^2 < |x - c|^2 < (r + t)^2, so no square root;
4. the winner's inliers over all active points are refitted algebraically (weighted Taubin,
   `fitting._init_shapes.taubin_ball`) and re-thresholded, keeping the refit only when it
   gains inliers (local optimisation: Chum, Matas & Kittler 2003, "Locally optimized
   RANSAC", DAGM);

then, on the host, the ball is refined by `fitting.fit_shape` with a robust loss on all points
(the points of the other primitives and the outliers are far from it and down-weighted, which
keeps the array shape, hence the compiled solve, the same in every round), and its inliers are
peeled off (Fischler & Bolles 1981, "Random sample consensus", CACM 24(6), sec. II; sequential
peeling as in Schnabel, Wahl & Klein 2007, "Efficient RANSAC for point-cloud shape detection").
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, PRNGKeyArray

from opifex.geometry import AbstractGeometry, Circle, Sphere
from opifex.geometry._numerics import eps
from opifex.geometry._validation import check_int

from ._fit import fit_shape
from ._init_shapes import _cloud, taubin_ball
from ._result import FitResult

_KINDS = {"circle": (2, Circle), "sphere": (3, Sphere)}


class RansacResult(eqx.Module):
    """Primitives found by `ransac_primitives`, in order of detection.

    Attributes:
        geometries: the fitted `Circle` / `Sphere` objects (refined when `refine=True`).
        inlier_masks: `(k, n)` disjoint masks: point i belongs to primitive j.
        inlier_counts: number of inliers of each primitive.
        kinds: the kind name of each primitive.
        fits: the `FitResult` of each refinement (`None` entries when `refine=False`).
    """

    geometries: tuple[AbstractGeometry, ...]
    inlier_masks: Bool[Array, "k n"]
    inlier_counts: tuple[int, ...]
    kinds: tuple[str, ...]
    fits: tuple[FitResult | None, ...]

    @property
    def unassigned(self) -> Bool[Array, " n"]:
        """Points claimed by no primitive (outliers)."""
        return ~jnp.any(self.inlier_masks, axis=0)


def _draw(key: PRNGKeyArray, cdf: Array, shape: tuple[int, ...]) -> Array:
    """Indices drawn uniformly among active points; cdf = cumsum(active)."""
    u = jax.random.randint(key, shape, 0, jnp.maximum(cdf[-1], 1))
    return jnp.searchsorted(cdf, u, side="right")


def _ball_through(p: Float[Array, "k d"]) -> tuple[Array, Array, Array]:
    """Circumscribed ball of d + 1 points: (center, radius, non-degenerate flag)."""
    q = p[1:] - p[0][None, :]
    norms = jnp.sqrt(jnp.sum(q * q, axis=1))
    # |det q| / prod |q_i| is the sine of the simplex's "angle": ~0 for collinear/coplanar
    det = jnp.linalg.det(q)
    ok = jnp.abs(det) > jnp.sqrt(eps(p.dtype)) * jnp.prod(norms) + eps(p.dtype)
    # double where: a degenerate system is replaced by the identity before the solve
    q_safe = jnp.where(ok, q, jnp.eye(q.shape[0], dtype=p.dtype))
    rel = jnp.linalg.solve(2 * q_safe, jnp.sum(q_safe * q_safe, axis=1))
    return p[0] + rel, jnp.sqrt(jnp.sum(rel * rel)), ok


def _inliers(x, c, r, t, active):
    d2 = jnp.sum((x - c[None, :]) ** 2, axis=1)
    return active & (d2 > jnp.maximum(r - t, 0) ** 2) & (d2 < (r + t) ** 2)


@functools.partial(jax.jit, static_argnames=("n_hypotheses", "n_score", "lo_steps"))
def _detect_ball(x, active, key, threshold, max_radius, n_hypotheses, n_score, lo_steps):
    d = x.shape[1]
    k_hyp, k_score = jax.random.split(key)
    cdf = jnp.cumsum(active.astype(jnp.int32))
    samples = x[_draw(k_hyp, cdf, (n_hypotheses, d + 1))]
    centers, radii, ok = jax.vmap(_ball_through)(samples)
    ok = ok & (radii < max_radius) & (radii > threshold)
    sub = x[_draw(k_score, cdf, (n_score,))]
    d2 = jnp.sum((sub[None, :, :] - centers[:, None, :]) ** 2, axis=2)
    lo = jnp.maximum(radii - threshold, 0)[:, None] ** 2
    hi = (radii + threshold)[:, None] ** 2
    counts = jnp.sum((d2 > lo) & (d2 < hi), axis=1)
    best = jnp.argmax(jnp.where(ok, counts, -1))
    c, r = centers[best], radii[best]
    mask = _inliers(x, c, r, threshold, active)
    for _ in range(lo_steps):
        c2, r2 = taubin_ball(x, mask.astype(x.dtype))
        mask2 = _inliers(x, c2, r2, threshold, active)
        better = jnp.sum(mask2) > jnp.sum(mask)
        c, r = jnp.where(better, c2, c), jnp.where(better, r2, r)
        mask = jnp.where(better, mask2, mask)
    return c, r, mask, jnp.sum(mask), jnp.any(ok)


def ransac_primitives(
    points: Float[ArrayLike, "n dim"],
    key: PRNGKeyArray,
    *,
    kinds: tuple[str, ...] = ("circle",),
    n_primitives: int = 1,
    threshold: float,
    n_hypotheses: int = 512,
    n_score: int = 4096,
    min_inliers: int | None = None,
    max_radius: float | None = None,
    lo_steps: int = 2,
    refine: bool = True,
    loss: str = "cauchy",
    loss_scale: float | None = None,
    max_steps: int = 100,
) -> RansacResult:
    """Detect up to `n_primitives` circles (2D) or spheres (3D) in `points`, greedily.

    Args:
        points: `(n, dim)` cloud: samples of several primitives plus outliers.
        key: PRNG key (the result is a deterministic function of it).
        kinds: primitive kinds to look for: `("circle",)` in 2D, `("sphere",)` in 3D; with
            several kinds each round keeps the hypothesis with most inliers.
        n_primitives: how many primitives to extract (fewer are returned when a round finds
            fewer than `min_inliers` inliers).
        threshold: inlier band half-width in distance units (a few noise sigmas).
        n_hypotheses: minimal samples drawn per round.  With inlier fraction w of the
            remaining points a good sample has probability ~ w^(d+1): 512 samples find a
            primitive holding a quarter of a 2D cloud with probability 1 - (1 - 0.25^3)^512.
        n_score: size of the random subset each hypothesis is scored on.
        min_inliers: stop when the best primitive has fewer inliers (default `dim + 2`).
        max_radius: reject hypotheses larger than this (default: the cloud's bounding-box
            diagonal), so near-collinear samples do not win with huge, flat balls.
        lo_steps: local-optimisation refits per round.
        refine: refine each primitive with `fitting.fit_shape` (robust loss) on all points.
        loss, loss_scale: the refinement's robust loss and scale (default scale `threshold`).
        max_steps: the refinement's solver budget.

    Returns:
        A `RansacResult`.
    """
    x = _cloud(points, None, min_points=1)
    n, dim = x.shape
    x_host = np.asarray(x)
    if not np.all(np.isfinite(x_host)):
        raise ValueError("points contains NaN or infinite coordinates")
    if isinstance(kinds, str) or not kinds:
        raise ValueError(f"kinds must be a non-empty tuple of names from {sorted(_KINDS)}")
    for kind in kinds:
        if kind not in _KINDS:
            raise ValueError(f"kinds must contain names from {sorted(_KINDS)}, got {kind!r}")
        if _KINDS[kind][0] != dim:
            raise ValueError(f"kind {kind!r} needs {_KINDS[kind][0]}D points, got {dim}D points")
    check_int(n_primitives, "n_primitives")
    check_int(n_hypotheses, "n_hypotheses")
    check_int(n_score, "n_score")
    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a positive number, got {threshold!r}")
    if n < dim + 1:
        raise ValueError(f"points needs at least {dim + 1} points for a {dim}D ball, got {n}")
    min_inliers = dim + 2 if min_inliers is None else min_inliers
    if max_radius is None:
        max_radius = float(np.linalg.norm(x_host.max(0) - x_host.min(0)))
    dtype = x.dtype
    thr = jnp.asarray(threshold, dtype)
    rmax = jnp.asarray(max_radius, dtype)
    active = jnp.ones(n, bool)
    geoms, masks, counts, found_kinds, fits = [], [], [], [], []
    for _ in range(n_primitives):
        key, sub = jax.random.split(key)
        best = None
        for kind in kinds:  # a loop over kinds (static, a handful), never over points
            c, r, mask, count, any_ok = _detect_ball(
                x, active, sub, thr, rmax, n_hypotheses, min(n_score, n), lo_steps
            )
            count = int(count)
            if bool(any_ok) and (best is None or count > best[3]):
                best = (kind, c, r, count)
        if best is None or best[3] < min_inliers:
            break
        kind, c, r, _ = best
        geom = _KINDS[kind][1](center=c, radius=r)
        fit = None
        if refine:
            fit = fit_shape(
                geom,
                x,
                loss=loss,
                loss_scale=float(threshold if loss_scale is None else loss_scale),
                max_steps=max_steps,
                chamfer=False,
            )
            geom = fit.geometry
        mask = _inliers(x, geom.center, geom.radius, thr, active)
        active = active & ~mask
        geoms.append(geom)
        masks.append(mask)
        counts.append(int(jnp.sum(mask)))
        found_kinds.append(kind)
        fits.append(fit)
    stacked = jnp.stack(masks) if masks else jnp.zeros((0, n), bool)
    return RansacResult(tuple(geoms), stacked, tuple(counts), tuple(found_kinds), tuple(fits))
