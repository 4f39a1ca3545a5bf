"""Exact ranks of boundary matrices over Z/p and the Betti numbers they give (host-side).

beta_k = n_k - rank d_k - rank d_{k+1}  (Hatcher, *Algebraic Topology*, 2002, Sec. 2.1 and
Thm. 2.44 for chi = sum (-1)^k beta_k).

Ranks are computed bottom-up with two exact shortcuts:

1. rank d_1 = n_0 - (number of components) over every field, because d_1 is the incidence
   matrix of a graph, which is totally unimodular; a spanning forest gives its column basis.
2. Cohomological clearing (de Silva, Morozov & Vejdemo-Johansson, *Dualities in persistent
   (co)homology*, Inverse Problems 27, 2011; Bauer, *Ripser*, J. Appl. Comput. Topol. 5, 2021,
   Sec. 3): if B is a set of (k-1)-simplices whose columns of d_{k-1} form a basis of its
   column space, a k-cycle vanishing outside B is zero (its support would be a dependent set
   of columns of d_{k-1}).  So the rows of d_k in B can be deleted without changing its rank,
   and only n_{k-1} - rank d_{k-1} rows remain.  The transposed (coboundary) columns of the
   remaining rows are reduced by the standard persistence column reduction (Edelsbrunner,
   Letscher & Zomorodian, Discrete Comput. Geom. 28, 2002); their pivot rows are a column
   basis of d_k, which is the set B for the next dimension.

Every step is exact integer arithmetic modulo p.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import minimum_spanning_tree

from ._faces import incidence


def spanning_forest(edge_ends: np.ndarray, n0: int) -> tuple[int, np.ndarray]:
    """Components and a spanning forest of a graph.

    Args:
        edge_ends: (e, 2) endpoints (rows into the vertex table), distinct, no self-loops.
        n0: number of vertices.

    Returns:
        The number of connected components and an (e,) bool mask of forest edges.
    """
    e = edge_ends.shape[0]
    if e == 0:
        return n0, np.zeros(0, bool)
    # unit weights: every spanning forest is minimal, so scipy's MST returns one
    # (disconnected graphs give a forest); the weight encodes the edge id + 1 so the forest
    # edges can be read back without a look-up.
    w = np.arange(1, e + 1, dtype=np.float64)
    g = sp.coo_matrix((w, (edge_ends[:, 0], edge_ends[:, 1])), shape=(n0, n0)).tocsr()
    tree = minimum_spanning_tree(g).tocoo()
    mask = np.zeros(e, bool)
    mask[tree.data.astype(np.int64) - 1] = True
    return n0 - int(mask.sum()), mask


def _reduce(indptr, rows, vals, order, apparent: dict[int, int], p: int) -> list[int]:
    """Column reduction with pivot = the smallest row index; returns the pivot rows.

    `apparent` maps pivot rows to the columns that own them without any reduction; only the
    columns in `order` are reduced, in that order, and an apparent column is materialised
    only when another column needs it.  Z/2 columns are sets (addition is symmetric
    difference), Z/p columns are dicts row -> coefficient with the pivot entry scaled to 1.
    """
    reduced: dict = {}

    def column(c):
        lo, hi = indptr[c], indptr[c + 1]
        if p == 2:
            return set(rows[lo:hi].tolist())
        return dict(zip(rows[lo:hi].tolist(), (vals[lo:hi] % p).tolist(), strict=True))

    def pivot_column(low):
        other = reduced.get(low)
        if other is None and low in apparent:
            other = column(apparent[low])
            if p != 2 and other[low] != 1:
                other = {r: (p - v) % p for r, v in other.items()}  # the entry is -1
            reduced[low] = other
        return other

    for c in order.tolist():
        col = column(c)
        while col:
            low = min(col)
            other = pivot_column(low)
            if other is None:
                if p != 2:
                    inv = pow(col[low], p - 2, p)
                    col = {r: v * inv % p for r, v in col.items()}
                reduced[low] = col
                break
            if p == 2:
                col ^= other
                continue
            factor = col[low]
            for r, v in other.items():
                nv = (col.get(r, 0) - factor * v) % p
                if nv:
                    col[r] = nv
                else:
                    col.pop(r, None)
            if low in col:  # the pivot must cancel; anything else is a bug, not a loop
                raise AssertionError("column reduction failed to cancel its pivot")
    return list(apparent) + [r for r in reduced if r not in apparent]


def restricted_rank(
    face_index: np.ndarray, n_lower: int, keep: np.ndarray, p: int
) -> tuple[int, np.ndarray]:
    """Rank over Z/p of d_k with its rows outside `keep` deleted, and a column basis of d_k.

    The transposed matrix is reduced: one column per kept (k-1)-simplex (its coboundary),
    rows the k-simplices, pivot = the lexicographically first coface, columns taken in
    decreasing lexicographic order.  A column is *apparent* when it is the first column (in
    that order) containing its own pivot row: nothing processed before it can touch that row,
    so it keeps its pivot unreduced (the apparent pairs of Bauer 2021, Sec. 3.5).  These are
    found vectorised; in Rips complexes they are nearly all columns, and the Python loop runs
    over the rest only.

    Args:
        face_index: (n_k, k + 1) from `incidence`: the (k-1)-faces of each k-simplex.
        n_lower: n_{k-1}.
        keep: (n_{k-1},) bool, the rows to keep (the complement of a column basis of d_{k-1}).
        p: a prime.

    Returns:
        The rank, and an (n_k,) bool mask of k-simplices whose columns form a basis of the
        column space of d_k.
    """
    n_k, q = face_index.shape
    basis = np.zeros(n_k, bool)
    if n_k == 0 or not np.any(keep):
        return 0, basis
    face = face_index.ravel()
    simplex = np.repeat(np.arange(n_k, dtype=np.int64), q)
    sign = np.tile(np.where(np.arange(q) % 2 == 0, 1, -1), n_k)
    sel = keep[face]
    # columns numbered in processing order: decreasing lexicographic order of the faces
    col = (n_lower - 1 - face)[sel]
    simplex, sign = simplex[sel], sign[sel]
    order = np.lexsort((simplex, col))
    col, simplex, sign = col[order], simplex[order], sign[order]
    cols, starts = np.unique(col, return_index=True)
    indptr = np.append(starts, len(col))
    first_row = simplex[starts]  # each column's initial pivot (its smallest row)
    local = np.repeat(np.arange(len(cols)), np.diff(indptr))
    first_col = np.full(n_k, len(cols), np.int64)
    np.minimum.at(first_col, simplex, local)
    is_apparent = first_col[first_row] == np.arange(len(cols))
    apparent = dict(
        zip(first_row[is_apparent].tolist(), np.flatnonzero(is_apparent).tolist(), strict=True)
    )
    piv = _reduce(indptr, simplex, sign, np.flatnonzero(~is_apparent), apparent, p)
    basis[np.asarray(piv, dtype=np.int64)] = True
    return len(piv), basis


def boundary_ranks(simplices: list[np.ndarray], n_vertices: int, p: int) -> list[int]:
    """rank d_k over Z/p for k = 0 .. dim + 1 (d_0 = d_{dim+1} = 0).

    Args:
        simplices: canonical tables, simplices[k] of shape (n_k, k + 1), all faces present.
        n_vertices: the vertex-index radix.
        p: a prime.
    """
    top = len(simplices) - 1
    ranks = [0] * (top + 2)
    if top < 1:
        return ranks
    ends = incidence(simplices[0], simplices[1], n_vertices)
    components, basis = spanning_forest(ends, len(simplices[0]))
    ranks[1] = len(simplices[0]) - components
    for k in range(2, top + 1):
        fi = incidence(simplices[k - 1], simplices[k], n_vertices)
        ranks[k], basis = restricted_rank(fi, len(simplices[k - 1]), ~basis, p)
    return ranks


def betti_from_ranks(counts: list[int], ranks: list[int]) -> tuple[int, ...]:
    """beta_k = n_k - rank d_k - rank d_{k+1}."""
    return tuple(int(counts[k] - ranks[k] - ranks[k + 1]) for k in range(len(counts)))
