"""Boundary-conforming triangle meshes of 2D geometries from their signed distance (DistMesh).

The algorithm is Persson & Strang, "A simple mesh generator in MATLAB", SIAM Review 46(2),
2004 (sec. 2-3): nodes on an equilateral lattice inside the region, a truss whose bars push
apart until every bar reaches its target length, nodes that leave the region projected back
along the SDF gradient, and a Delaunay retriangulation whenever a node has moved more than a
fraction of the mesh size.

One departure, on by default (`conform_boundary`): before the relaxation every boundary
component is seeded with nodes spaced evenly by arc length, about h apart, with an integer
number of segments between consecutive corners (`_boundary.py`: the component's curve by
marching squares on the SDF, the 1D step of gmsh), and these nodes are projected onto the
boundary at every step, so they only slide along it.  Plain DistMesh leaves the boundary
node count to the force balance: on holes a few h across it gave boundary edges up to 1.66 h
(plate with two holes, h = 0.17) and 1.82 h (slotted annulus, h = 0.11), with chords that
sag up to 2.8x as far from the circle as h^2 / (8 R) (2.1x gmsh's).

The split: the force iterations between retriangulations run in one jitted `while_loop`
(nodes padded to a power of two, bars to the static capacity 3 times that, forces
accumulated with `segment_sum`), and the Delaunay retriangulation (scipy) runs on the host.
The node count is fixed after the initial lattice and rounded up to its bucket, so the loop
compiles once per structure and bucket, not once per node count.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float
from scipy.spatial import Delaunay, cKDTree

from .._base import AbstractGeometry
from .._numerics import safe_div, safe_norm
from .._validation import check_int
from ._boundary import GRID, boundary_grid, seed_boundary
from ._corners import find_corners, project_to_boundary, sdf_and_gradient
from ._padding import bucket, padded_apply, padded_distance
from ._triangle_mesh import TriangleMesh, unique_edges

# Constants of Persson & Strang (2004), sec. 3: Fscale pushes bars 20 % longer than the
# target so that the truss is under compression and nodes spread to the boundary; deltat is
# the forward-Euler step; ttol the retriangulation trigger and dptol the stopping tolerance,
# both relative to h; geps the inside tolerance.
FSCALE, DELTAT, TTOL, DPTOL, GEPS = 1.2, 0.2, 0.1, 1e-3, 1e-3
# Heavy-ball momentum (Polyak, USSR Comput. Math. Math. Phys. 4(5), 1964): each step adds
# MOMENTUM times the previous step's displacement.  Why: forward Euler on the compressed truss
# is slow exactly where the mesh must still change -- a node creeping onto a straight side
# through a flat triangle, or the truss leaving a saddle (the fixed-topology step map of the
# plate with two holes at h = 0.1 has eigenvalues up to 1.01: 1 % growth per step) -- so
# plain DistMesh lingered for hundreds of steps with the motion just above DPTOL h and missed
# the 500-step cap at h = 0.07, 0.09, 0.1, 0.11 on that plate and on the slotted annulus.
# Raising DELTAT instead is ruled out by the stiff modes (step-map eigenvalue -0.16 at 0.2:
# forward Euler is unstable past about 0.35); momentum speeds the slow modes by 1 / (1 - 0.5)
# and leaves the stiff ones stable (heavy ball needs DELTAT * lambda_max < 2 (1 + MOMENTUM)).
MOMENTUM = 0.5
# With seeded boundary nodes (`conform_boundary`), lattice nodes within BAND h of the
# boundary are dropped: the lattice's rows are h sqrt(3) / 2 apart, so the first kept row
# starts between 0.5 h and 1.4 h inside, where the relaxation settles it at about 0.87 h
BAND = 0.5
# Bars between two boundary nodes (seeded or fixed) are BOUNDARY_STIFFNESS times stiffer
# than the others.  Why: a sliding node is also pushed along the boundary by its interior
# bars, and with equal stiffness that unevened the seeded spacing to 0.80-1.20 h on the
# plate's holes; at 2 it stays within 0.9-1.1 h.  Stiffer chains are unstable under the
# heavy-ball step (at 4 the plate oscillated and hit the step cap at every h tried: the
# chain's tangential modes are the stiff ones, DELTAT * lambda past 2 (1 + MOMENTUM)).
BOUNDARY_STIFFNESS = 2.0


class _Relaxed(NamedTuple):
    points: Array
    velocity: Array
    steps: Array
    converged: Array


@functools.partial(jax.jit, static_argnames=("size_function",))
def _relax(
    geometry: AbstractGeometry,
    points: Array,
    velocity: Array,
    bars: Array,
    stiffness: Array,
    fixed: Array,
    sliding: Array,
    h: Array,
    max_steps: Array,
    size_function: Callable | None,
) -> _Relaxed:
    """Force iterations on a fixed connectivity until a node drifts by TTOL * h from where it
    was at the last triangulation, the motion stops (DPTOL * h), or `max_steps` is reached.
    `velocity` is the last step's displacement (the heavy-ball memory), carried across
    retriangulations because the nodes' positions are continuous through them.  `stiffness`
    weighs each bar's force (0: a padding bar); `fixed` nodes (corners, padding) never move;
    `sliding` nodes are projected onto the boundary after every step."""
    n = points.shape[0]
    i, j = bars[:, 0], bars[:, 1]
    w = (stiffness > 0).astype(points.dtype)
    start = points

    def step(p, v):
        vec = p[i] - p[j]
        length = safe_norm(vec)
        if size_function is None:
            target = jnp.ones_like(length)
        else:
            target = size_function(0.5 * (p[i] + p[j])).astype(p.dtype)
        # target lengths scaled so the bars' total squared length matches the truss's
        # (Persson & Strang 2004, eq. (2.4)), times FSCALE for compression
        scale = jnp.sqrt(jnp.sum(w * length**2) / jnp.sum(w * target**2))
        force = stiffness * jnp.maximum(FSCALE * scale * target - length, 0.0)  # repulsive only
        fvec = safe_div(force, length)[:, None] * vec
        total = jax.ops.segment_sum(fvec, i, n) - jax.ops.segment_sum(fvec, j, n)
        total = jnp.where(fixed[:, None], 0.0, total)
        moved = p + DELTAT * total + MOMENTUM * v
        d, g = sdf_and_gradient(geometry, moved)
        # nodes outside are projected back (Persson & Strang); seeded boundary nodes are
        # projected from either side, so they stay on the boundary and only slide along it
        # (fixed and padding nodes are never moved, even if they sit outside)
        project = ((d > 0) | sliding) & ~fixed
        back = moved - safe_div(d, jnp.sum(g * g, -1))[:, None] * g
        moved = jnp.where(project[:, None], back, moved)
        # convergence is judged on the force step, not the momentum: Persson & Strang's test
        # that every interior bar force is small (DPTOL h).  Free nodes on the boundary keep
        # being pushed outward and projected back by design, so they are left out; sliding
        # nodes count with the tangential part of their step, the part that moves them
        slide = safe_norm(moved - p - MOMENTUM * v)
        motion = jnp.where(d < -GEPS * h, DELTAT * safe_norm(total), 0.0)
        motion = jnp.where(sliding & ~fixed, slide, motion)
        # the displacement after projection is the memory: a node pushed out and projected
        # back keeps only its tangential motion; fixed nodes keep none
        v = jnp.where(fixed[:, None], 0.0, moved - p)
        return moved, v, jnp.max(motion) / h

    def cond(state):
        p, _, k, motion = state
        drift = jnp.max(safe_norm(p - start)) / h
        return (k < max_steps) & (motion >= DPTOL) & (drift <= TTOL)

    def body(state):
        p, v, k, _ = state
        p, v, motion = step(p, v)
        return p, v, k + 1, motion

    init = (points, velocity, jnp.asarray(0), jnp.asarray(jnp.inf, points.dtype))
    p, v, k, motion = jax.lax.while_loop(cond, body, init)
    return _Relaxed(p, v, k, motion < DPTOL)


def _lattice(geometry: AbstractGeometry, h: float, dtype) -> np.ndarray:
    """Equilateral lattice of spacing h over the bounding box (rows h sqrt(3)/2 apart, every
    other row shifted by h / 2; Persson & Strang 2004, sec. 3, step 1)."""
    b = np.asarray(geometry.bounds, np.float64)
    xs = np.arange(b[0, 0], b[0, 1] + 0.5 * h, h)
    ys = np.arange(b[1, 0], b[1, 1] + 0.5 * h, h * np.sqrt(3) / 2)
    x, y = np.meshgrid(xs, ys, indexing="xy")
    x = x + (np.arange(ys.size)[:, None] % 2) * (h / 2)
    return np.stack([x.ravel(), y.ravel()], -1).astype(dtype)


def _triangulate(geometry: AbstractGeometry, p: np.ndarray, h: float) -> np.ndarray:
    """Delaunay triangles whose centroid lies inside by more than GEPS * h."""
    tri = Delaunay(p).simplices
    centroids = p[tri].mean(axis=1)
    keep = padded_distance(geometry, centroids) < -GEPS * h
    return tri[keep]


class MeshStats(NamedTuple):
    """How the relaxation went: force steps, retriangulations, and whether it converged."""

    steps: int
    retriangulations: int
    converged: bool


def triangulate(
    geometry: AbstractGeometry,
    h: float,
    size_function: Callable[[Array], Array] | None = None,
    fixed_points: Float[ArrayLike, "k 2"] | None = None,
    detect_corners: bool = True,
    max_iterations: int = 500,
    seed: int = 0,
    return_stats: bool = False,
    conform_boundary: bool = True,
) -> TriangleMesh | tuple[TriangleMesh, MeshStats]:
    """Boundary-conforming triangle mesh of a 2D geometry with edge length about `h`.

    Args:
        geometry: a 2D opifex geometry (any SDF: primitives, CSG, smooth blends).
        h: target edge length (with `size_function`: the smallest one, the lattice spacing).
        size_function: optional relative size `f(points (k, 2)) -> (k,)`, jnp-traceable
            and >= 1 (edges come out about `h * f`); initial nodes are thinned with
            probability `1 - min(f)^2 / f^2` (Persson & Strang 2004, sec. 3, step 2).
        fixed_points: `(k, 2)` nodes that never move (e.g. corners).
        detect_corners: also fix the sharp corners found by `find_corners(geometry, h)`.
        max_iterations: cap on the number of force steps.
        seed: for the thinning with a size function.
        return_stats: also return `MeshStats`.
        conform_boundary: seed every boundary component with nodes evenly spaced by arc
            length (about `h`, or `h * f`) that slide along it during the relaxation,
            instead of leaving the boundary to the nodes the force balance pushes there
            (Persson & Strang's original).  Boundary edges then stay at most 1.3 h long
            (0.9-1.2 h on smooth pieces; an arc of 1.3-1.5 h between two corners is
            split in two).

    Returns:
        A `TriangleMesh` (and `MeshStats` if asked).  Unused nodes are dropped; nodes on
        boundary edges are projected onto the boundary at the end.
    """
    if not isinstance(geometry, AbstractGeometry) or geometry.dim != 2:
        raise ValueError("geometry must be a 2D opifex geometry")
    if isinstance(h, bool) or not np.isscalar(h) or not float(h) > 0:
        raise ValueError(f"h must be a positive float, got {h!r}")
    check_int(max_iterations, "max_iterations")
    h = float(h)
    dtype = np.dtype(geometry.bounds.dtype)
    fixed = np.zeros((0, 2), dtype)
    if fixed_points is not None:
        fixed = np.asarray(fixed_points, dtype)
        if fixed.ndim != 2 or fixed.shape[1] != 2:
            raise ValueError(f"fixed_points must have shape (k, 2), got {fixed.shape}")
    if detect_corners:
        fixed = np.concatenate([fixed, np.asarray(find_corners(geometry, h), dtype)])
    if fixed.shape[0]:
        # drop duplicates (a user corner also detected)
        keep = [0]
        for k in range(1, fixed.shape[0]):
            if np.min(np.linalg.norm(fixed[keep] - fixed[k], axis=1)) > 1e-3 * h:
                keep.append(k)
        fixed = fixed[keep]

    # one padded SDF call for the lattice, the fixed points and the marching-squares grid
    # (each distinct padded size is one more compilation of the distance)
    p = _lattice(geometry, h, dtype)
    grid = boundary_grid(geometry, GRID * h)[0] if conform_boundary else np.zeros((0, 2), dtype)
    d_all = padded_distance(geometry, np.concatenate([p, fixed, grid]))
    d, d_fixed = d_all[: p.shape[0]], d_all[p.shape[0] : p.shape[0] + fixed.shape[0]]
    d_grid = d_all[p.shape[0] + fixed.shape[0] :]
    p, d = p[d < GEPS * h], d[d < GEPS * h]
    f = np.ones(p.shape[0])
    if size_function is not None:
        f = np.asarray(size_function(jnp.asarray(p)), np.float64)
        if f.shape != (p.shape[0],) or not np.all(f > 0):
            raise ValueError("size_function must return positive values of shape (k,)")
        r0 = 1.0 / f**2
        keep = np.random.default_rng(seed).random(p.shape[0]) < r0 / r0.max()
        p, d, f = p[keep], d[keep], f[keep]
    boundary = np.zeros((0, 2), dtype)
    if conform_boundary:
        boundary = seed_boundary(geometry, h, fixed, size_function, d_grid)
        # the seeded nodes own the boundary: lattice nodes nearer than BAND h f to it (and
        # so, the SDF being 1-Lipschitz, to every seeded node) would only crowd them
        p = p[d < -BAND * h * f]
    if fixed.shape[0] or boundary.shape[0]:
        # lattice nodes closer than h / 2 to a fixed node would only be pushed away
        anchors = np.concatenate([fixed, boundary])
        dist, _ = cKDTree(anchors).query(p) if p.shape[0] else (np.zeros(0), None)
        p = np.concatenate([fixed, boundary, p[dist > 0.5 * h]])
    if p.shape[0] < 3:
        raise ValueError(f"h = {h} is too coarse for this geometry: {p.shape[0]} nodes")
    n, n_fixed, n_seeded = p.shape[0], fixed.shape[0], boundary.shape[0]
    # nodes padded to a power of two (fixed, no bars) so that meshes of similar size share
    # one compiled relaxation (_padding.py): the node count no longer decides the program
    cap_n = bucket(n)
    is_fixed = np.arange(cap_n) < n_fixed
    is_fixed[n:] = True
    sliding = (np.arange(cap_n) >= n_fixed) & (np.arange(cap_n) < n_fixed + n_seeded)
    # nodes whose bars along the boundary are stiffened: the seeded ones and the fixed
    # ones on the boundary (a user's fixed point may be interior)
    on_boundary = np.zeros(n, bool)
    on_boundary[n_fixed : n_fixed + n_seeded] = True
    if n_fixed and n_seeded:
        on_boundary[:n_fixed] = np.abs(d_fixed) < GEPS * h
    capacity = 3 * cap_n  # a planar triangulation of n nodes has at most 3n - 3 edges
    h_arr = jnp.asarray(h, dtype)
    fixed_j, sliding_j = jnp.asarray(is_fixed), jnp.asarray(sliding)

    steps, retri, converged = 0, 0, False
    padded = np.concatenate([p, np.broadcast_to(p[:1], (cap_n - n, 2))])
    velocity = jnp.zeros_like(jnp.asarray(padded))
    while steps < max_iterations and not converged:
        tri = _triangulate(geometry, p, h)
        retri += 1
        edges = unique_edges(tri)[0]
        bars = np.zeros((capacity, 2), np.int32)
        bars[: edges.shape[0]] = edges
        along = on_boundary[edges[:, 0]] & on_boundary[edges[:, 1]]
        stiffness = np.zeros(capacity, dtype)
        stiffness[: edges.shape[0]] = np.where(along, BOUNDARY_STIFFNESS, 1.0)
        padded[:n] = p
        out = _relax(
            geometry,
            jnp.asarray(padded),
            velocity,
            jnp.asarray(bars),
            jnp.asarray(stiffness),
            fixed_j,
            sliding_j,
            h_arr,
            max_steps=jnp.asarray(max_iterations - steps),
            size_function=size_function,
        )
        p, velocity = np.asarray(out.points)[:n], out.velocity
        steps += int(out.steps)
        converged = bool(out.converged)

    tri = _triangulate(geometry, p, h)
    used = np.unique(tri)
    remap = np.full(n, -1, np.int64)
    remap[used] = np.arange(used.size)
    mesh = TriangleMesh(p[used], remap[tri])
    project = np.asarray(mesh.boundary_nodes) & ~is_fixed[:n][used]
    if project.any():
        pts = np.asarray(mesh.points).copy()
        # padded like the seeding's projection, so the two share one compiled program
        size = bucket(max(int(project.sum()), 2 * n_seeded))
        pts[project] = padded_apply(
            lambda x: project_to_boundary(geometry, x, 6), pts[project], size=size
        )
        mesh = TriangleMesh(pts, np.asarray(mesh.triangles))
    stats = MeshStats(steps=steps, retriangulations=retri, converged=converged)
    return (mesh, stats) if return_stats else mesh
