"""Vietoris-Rips complexes of point clouds: neighbour pairs, then vectorised clique expansion."""

from __future__ import annotations

import numbers

import jax
import numpy as np
from jaxtyping import ArrayLike
from scipy.spatial import cKDTree

from .._numerics import as_float_array


def rips_edges(points: np.ndarray, max_edge_length: float) -> np.ndarray:
    """All pairs i < j with |x_i - x_j| <= max_edge_length, sorted lexicographically."""
    if points.shape[0] < 2:
        return np.zeros((0, 2), np.int64)
    # a k-d tree keeps this O(n log n + pairs) instead of the O(n^2) distance matrix
    pairs = cKDTree(points).query_pairs(max_edge_length, output_type="ndarray").astype(np.int64)
    pairs = np.sort(pairs, axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def flag_expansion(edges: np.ndarray, n: int, max_dim: int) -> list[np.ndarray]:
    """Clique (flag) complex of a graph up to dimension `max_dim`.

    A (k+1)-clique extends a k-clique v_0 < ... < v_k by a neighbour w > v_k of v_k that is
    adjacent to every v_j (Zomorodian, *Fast construction of the Vietoris-Rips complex*,
    Computers & Graphics 34, 2010, Sec. 4, "incremental expansion").  Each step is vectorised
    over all cliques: candidates come from the upper-neighbour lists (CSR), adjacency is
    tested by binary search in the sorted edge keys i * n + j.

    Args:
        edges: (e, 2) rows i < j, sorted lexicographically, no duplicates.
        n: number of vertices.
        max_dim: the largest simplex dimension to build.

    Returns:
        Tables [vertices (n, 1), edges (e, 2), triangles (t, 3), ...] up to `max_dim`, each
        sorted lexicographically (the order in which the expansion generates them).
    """
    out = [np.arange(n, dtype=np.int64)[:, None]]
    if max_dim < 1:
        return out
    out.append(edges)
    if max_dim < 2 or edges.shape[0] == 0:
        return out
    deg = np.bincount(edges[:, 0], minlength=n)
    indptr = np.concatenate([[0], np.cumsum(deg)])
    nbrs = edges[:, 1]
    keys = edges[:, 0] * n + edges[:, 1]
    cliques = edges
    for k in range(2, max_dim + 1):
        last = cliques[:, -1]
        cnt = deg[last]
        total = int(cnt.sum())
        if total == 0:
            break
        parent = np.repeat(np.arange(cliques.shape[0]), cnt)
        offset = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        w = nbrs[indptr[last][parent] + offset]
        ok = np.ones(total, bool)
        for j in range(k - 1):
            key = cliques[parent, j] * n + w
            pos = np.minimum(np.searchsorted(keys, key), len(keys) - 1)
            ok &= keys[pos] == key
        if not np.any(ok):
            break
        cliques = np.concatenate([cliques[parent[ok]], w[ok, None]], axis=1)
        out.append(cliques)
    return out


def vietoris_rips(points: ArrayLike, max_edge_length: float, max_dim: int = 2):
    """The Vietoris-Rips complex: every set of points with pairwise distances <= a threshold.

    A simplex {x_0, ..., x_k} is included iff |x_i - x_j| <= `max_edge_length` for all i, j
    and k <= `max_dim` (Edelsbrunner & Harer, *Computational Topology*, 2010, Sec. III.2).
    The combinatorics is built on the host (NumPy/scipy); the points become the complex's
    `vertices`, a differentiable leaf, in their own dtype.

    Args:
        points: (n, d) point cloud (concrete, not traced).
        max_edge_length: the distance threshold (>= 0).
        max_dim: the largest simplex dimension (>= 0).

    Returns:
        A `SimplicialComplex` with all n points as vertices.
    """
    from ._simplicial import SimplicialComplex

    if isinstance(points, jax.core.Tracer):
        raise ValueError(
            "points must be concrete (not traced): the Rips complex is built on the host"
        )
    x = as_float_array(points)
    if x.ndim != 2:
        raise ValueError(f"points must have shape (n, d), got shape {tuple(x.shape)}")
    if isinstance(max_dim, bool) or not isinstance(max_dim, numbers.Integral) or max_dim < 0:
        raise ValueError(f"max_dim must be a non-negative int, got {max_dim!r}")
    r = float(max_edge_length)
    if not np.isfinite(r) or r < 0:
        raise ValueError(f"max_edge_length must be a finite number >= 0, got {max_edge_length!r}")
    pts = np.asarray(x, np.float64)
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    tables = flag_expansion(rips_edges(pts, r), pts.shape[0], int(max_dim))
    return SimplicialComplex._from_canonical(x, tables)
