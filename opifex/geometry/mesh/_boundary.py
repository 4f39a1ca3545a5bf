"""Boundary loops of a 2D SDF (marching squares) and mesh nodes spaced evenly along them.

Why: DistMesh (Persson & Strang, SIAM Review 46(2), 2004) gets its boundary nodes from the
force balance alone -- interior nodes pushed out and projected back -- so nothing fixes how
many land on each boundary component.  On a hole a few h across too few arrive, and its
edges come out up to 1.2-1.4 h long with about twice the chord error of a mesher that meshes
the boundary first (gmsh: 1D mesh of every curve, spacing rounded so a closed curve gets an
integer number of segments; Geuzaine & Remacle, IJNME 79(11), 2009, sec. 5).  Here the
boundary curves are recovered from the SDF alone, and seeded the same way before the
relaxation.

Host-side setup (numpy): the SDF is sampled once on a grid (one padded, jitted call), the rest
is index arithmetic on the grid's sign changes.
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from .._base import AbstractGeometry
from ._corners import project_to_boundary
from ._padding import bucket, padded_apply, padded_distance

# At most this many h per seeded boundary edge: an arc whose rounded segment count would
# give longer ones gets one segment more.  Only arcs of one segment between two corners can
# reach it (rounding alone allows 1.5 h on an arc of 1.49 h; on longer arcs it gives at
# most 1.25 h).  The price is short edges on such arcs: the slot end of the slotted annulus,
# 1.33 h at h = 0.15, becomes two 0.67 h edges, and its worst triangle 32.7 instead of 37.4
# degrees -- the target (1.3 h) is kept over that local angle.
MAX_SEEDED = 1.3
# tolerance of both rounding tests, in units of h (see `_segments`)
TIE = 1e-3
# marching-squares grid step, in units of h: fine enough that the arc lengths (and the
# loops of features a few h wide, like the annulus' slot) come out right
GRID = 0.25


def boundary_grid(geometry: AbstractGeometry, spacing: float) -> tuple[np.ndarray, tuple]:
    """The nodes `(nx * ny, 2)` of the marching-squares grid of `spacing` over the bounds
    plus a margin of two steps, and its shape `(nx, ny)`; a caller evaluates the SDF on
    them in the same padded call as its other points (one compiled distance, not two)."""
    b = np.asarray(geometry.bounds, np.float64)
    lo = b[:, 0] - 2.0 * spacing
    nx, ny = (int(np.ceil((b[i, 1] + 2.0 * spacing - lo[i]) / spacing)) + 1 for i in range(2))
    gx, gy = np.meshgrid(lo[0] + spacing * np.arange(nx), lo[1] + spacing * np.arange(ny))
    pts = np.stack([gx.T.ravel(), gy.T.ravel()], -1).astype(np.dtype(geometry.bounds.dtype))
    return pts, (nx, ny)


def trace_boundary(
    geometry: AbstractGeometry, spacing: float, values: np.ndarray | None = None
) -> list[np.ndarray]:
    """Closed polylines of the zero level set by marching squares on a `spacing` grid.

    Marching squares (the 2D case of Lorensen & Cline, SIGGRAPH 1987): each grid edge whose
    end values differ in sign carries one crossing (linear interpolation of the SDF); each
    cell joins its crossings in pairs, saddle cells by the sign of the mean of the four
    corners (the asymptotic decider's simpler cousin; Nielson & Hamann, Vis 1991).  Every
    crossing then lies on exactly two cell segments, so the segments form disjoint cycles,
    one per boundary component that the grid resolves.

    Args:
        geometry: a 2D geometry with finite `bounds`.
        spacing: grid spacing; features thinner than it may be missed or merged.
        values: the SDF at the nodes of `boundary_grid(geometry, spacing)`, if already
            evaluated.

    Returns:
        A list of `(k, 2)` float64 arrays, each a closed loop (last vertex not repeated).
    """
    pts, (nx, ny) = boundary_grid(geometry, spacing)
    if values is None:
        values = padded_distance(geometry, pts)
    v = np.array(values, np.float64).reshape(nx, ny)
    gx, gy = (c.astype(np.float64).reshape(nx, ny) for c in pts.T)
    # the border rows count as outside, so every loop closes inside the grid even if the
    # bounds are too tight
    v[[0, -1], :] = np.maximum(v[[0, -1], :], spacing)
    v[:, [0, -1]] = np.maximum(v[:, [0, -1]], spacing)
    inside = v < 0

    # crossings: horizontal edges (i, j)-(i+1, j) first, then vertical (i, j)-(i, j+1)
    n_h = (nx - 1) * ny
    cross_h = inside[:-1, :] != inside[1:, :]
    cross_v = inside[:, :-1] != inside[:, 1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_h = np.where(cross_h, v[:-1, :] / (v[:-1, :] - v[1:, :]), 0.0)
        t_v = np.where(cross_v, v[:, :-1] / (v[:, :-1] - v[:, 1:]), 0.0)
    pos = np.concatenate(
        [
            np.stack([(gx[:-1, :] + spacing * t_h).ravel(), gy[:-1, :].ravel()], -1),
            np.stack([gx[:, :-1].ravel(), (gy[:, :-1] + spacing * t_v).ravel()], -1),
        ]
    )
    crossed = np.concatenate([cross_h.ravel(), cross_v.ravel()])

    # each cell's edges in counter-clockwise order: bottom, right, top, left
    ci, cj = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    ci, cj = ci.ravel(), cj.ravel()
    edges = np.stack(
        [ci * ny + cj, n_h + (ci + 1) * (ny - 1) + cj, ci * ny + cj + 1, n_h + ci * (ny - 1) + cj],
        -1,
    )
    flags = crossed[edges]
    count = flags.sum(axis=1)
    two = count == 2
    # the two crossed edges of a simple cell, in their counter-clockwise order
    order = np.argsort(~flags[two], axis=1, kind="stable")[:, :2]
    segments = [np.take_along_axis(edges[two], order, axis=1)]
    four = count == 4
    if four.any():
        e4 = edges[four]
        i4, j4 = ci[four], cj[four]
        centre = 0.25 * (v[i4, j4] + v[i4 + 1, j4] + v[i4 + 1, j4 + 1] + v[i4, j4 + 1])
        # corners 00 and 11 joined through the centre: cut off 10 and 01 (bottom-right,
        # top-left), otherwise cut off 00 and 11 (bottom-left, right-top)
        joined = inside[i4, j4] == (centre < 0)
        first = np.where(joined[:, None], e4[:, [0, 1]], e4[:, [0, 3]])
        second = np.where(joined[:, None], e4[:, [2, 3]], e4[:, [1, 2]])
        segments += [first, second]
    seg = np.concatenate(segments)
    if seg.shape[0] == 0:
        return []

    # neighbours of each crossing: it is the end of exactly two segments
    ends = np.concatenate([seg[:, 0], seg[:, 1]])
    other = np.concatenate([seg[:, 1], seg[:, 0]])
    by_end = np.argsort(ends, kind="stable")
    ids, counts = np.unique(ends, return_counts=True)
    if not np.all(counts == 2):  # cannot happen for a sign field; guard the invariant
        raise RuntimeError("marching squares produced an open curve")
    compact = np.full(crossed.size, -1, np.int64)
    compact[ids] = np.arange(ids.size)
    nbr = compact[other[by_end]].reshape(-1, 2).tolist()

    loops = []
    visited = np.zeros(ids.size, bool)
    for start in range(ids.size):
        if visited[start]:
            continue
        cycle, prev, cur = [start], start, nbr[start][0]
        visited[start] = True
        while cur != start:
            cycle.append(cur)
            visited[cur] = True
            a, c = nbr[cur]
            prev, cur = cur, (c if a == prev else a)
        loops.append(pos[ids[np.asarray(cycle)]])
    return loops


def _place_on_arc(path: np.ndarray, weight: np.ndarray, m: int) -> np.ndarray:
    """The m - 1 points strictly between the ends of the polyline `path (k, 2)` that split
    the integral of `weight` (one per segment, per unit length) into m equal parts."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg * weight)])
    targets = cum[-1] * np.arange(1, m) / m
    k = np.clip(np.searchsorted(cum, targets, side="right") - 1, 0, seg.size - 1)
    inc = cum[k + 1] - cum[k]
    frac = np.where(inc > 0, (targets - cum[k]) / np.where(inc > 0, inc, 1.0), 0.0)
    return path[k] + frac[:, None] * (path[k + 1] - path[k])


def _segments(length: float) -> int:
    """Segment count for an arc of `length` (in units of the local h): rounded (halves up),
    at least one, and one more whenever that leaves segments longer than MAX_SEEDED h.

    Both tests allow TIE: a measured length is only that accurate (corner estimates, the
    polyline), and an exact tie of the geometry -- the slotted annulus' slot end is 2.5 h
    at h = 0.08, a side 1.3005 h at h = 0.2 -- must not fall differently on mirror-image
    arcs."""
    m = max(1, int(np.floor(length + 0.5 + TIE)))
    return m + 1 if length / m > MAX_SEEDED + TIE else m


def seed_boundary(
    geometry: AbstractGeometry,
    h: float,
    corners: np.ndarray,
    size_function: Callable | None = None,
    grid_values: np.ndarray | None = None,
) -> np.ndarray:
    """Nodes spaced evenly by arc length (in units of h, or of `h * size_function`) along
    every boundary component, between the `corners` that lie on it.

    Each closed loop without corners gets `max(3, ceil(L / h))` nodes; each arc between
    two consecutive corners `round(L / h)` segments (one more if that leaves them longer
    than MAX_SEEDED h), so a closed curve has an integer number of about-h segments (the 1D
    step of gmsh; Geuzaine & Remacle 2009, sec. 5).  Arcs between corners round to nearest
    rather than up: rounding up splits short straight pieces (the annulus' slot sides) into
    edges of 0.5-0.7 h next to h-sized triangles.  Loops shorter than h (features the mesh
    cannot resolve) get no nodes.  Positions are found on the marching-squares polyline of
    spacing GRID h and projected onto the boundary by Newton steps.

    Args:
        geometry: a 2D geometry.
        h: target edge length (the smallest one with a size function).
        corners: `(c, 2)` fixed nodes; those within h / 2 of a loop split it into arcs.
        size_function: the relative size `f(points (k, 2)) -> (k,)` of `triangulate`.
        grid_values: the SDF on `boundary_grid(geometry, h / 4)`, if already evaluated.

    Returns:
        `(b, 2)` boundary nodes, corners not included.
    """
    dtype = np.dtype(geometry.bounds.dtype)
    loops = trace_boundary(geometry, GRID * h, grid_values)
    if not loops:
        return np.zeros((0, 2), dtype)
    if size_function is not None:
        # 1 / f per unit length along the arc: the number of h f steps it holds; f once
        # for every segment midpoint of every loop
        mids = np.concatenate([0.5 * (lp + np.roll(lp, -1, axis=0)) for lp in loops])
        f = np.asarray(size_function(jnp.asarray(mids)), np.float64)
        weights = np.split(1.0 / f, np.cumsum([lp.shape[0] for lp in loops])[:-1])
    else:
        weights = [np.ones(lp.shape[0]) for lp in loops]
    corners = np.asarray(corners, np.float64).reshape(-1, 2)
    nodes = []
    for lp, w in zip(loops, weights, strict=True):
        closed = np.concatenate([lp, lp[:1]])
        seg_len = np.linalg.norm(np.diff(closed, axis=0), axis=1)
        if np.sum(seg_len * w) < h:
            continue
        # corners on this loop, put in place of their nearest polyline vertex; the other
        # vertices within 2 grid steps of a corner are dropped: marching squares cuts a
        # corner off, and that chamfer would shorten or lengthen the two arcs meeting there
        # by up to a grid step each, differently on mirror-image corners (the slotted
        # annulus' two slot sides got different segment counts)
        at = []
        if corners.shape[0]:
            d = np.linalg.norm(lp[None, :, :] - corners[:, None, :], axis=-1)
            near = np.argmin(d, axis=1)
            on_loop = np.flatnonzero(d[np.arange(corners.shape[0]), near] < 0.5 * h)
            if on_loop.size:
                lp = lp.copy()
                lp[near[on_loop]] = corners[on_loop]
                keep = np.all(d[on_loop] > 0.5 * h, axis=0)
                keep[near[on_loop]] = True
                lp, w = lp[keep], w[keep]
                at = sorted(set(np.cumsum(keep)[near[on_loop]] - 1))
        if not at:
            # a closed curve (a hole) rounds up, as gmsh does (Geuzaine & Remacle 2009,
            # sec. 5: floor(L / h) + 1 segments), so its edges start at most h long and its
            # chords sag at most h^2 / (8 R): rounding to nearest gave 9 edges of 1.03 h on
            # a hole of r = 1.5 h, and 1.5x gmsh's chord error once the nodes had slid
            length = float(np.sum(seg_len * w)) / h
            m = max(3, int(np.ceil(length - TIE)))
            nodes.append(closed[:1])
            nodes.append(_place_on_arc(closed, w, m))
            continue
        for a, b in zip(at, [*at[1:], at[0] + lp.shape[0]], strict=True):
            idx = np.arange(a, b + 1) % lp.shape[0]
            path, wa = lp[idx], w[idx[:-1]]
            length = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1) * wa)) / h
            nodes.append(_place_on_arc(path, wa, _segments(length)))
    if not nodes:
        return np.zeros((0, 2), dtype)
    x = np.concatenate(nodes).astype(dtype)
    # padded to twice the count: `triangulate` projects its final boundary nodes (a few
    # more than these) with the same padded size, so one program serves both
    return padded_apply(
        lambda y: project_to_boundary(geometry, y, 6), x, size=bucket(2 * x.shape[0])
    )
