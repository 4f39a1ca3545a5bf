"""Host-side combinatorics of simplices: canonical order, face look-up, boundary incidence.

A k-simplex is a row of k + 1 strictly increasing vertex indices; a table of k-simplices is
sorted lexicographically without duplicates.  Rows are compared through one sortable key per
row (mixed-radix integers, or big-endian bytes when the integers would overflow), so sorting,
de-duplication and look-up are single vectorised NumPy calls.
"""

from __future__ import annotations

import numpy as np

_INT64_MAX = np.iinfo(np.int64).max


def row_keys(rows: np.ndarray, n: int) -> np.ndarray:
    """One key per row whose order is the lexicographic order of the rows.

    Args:
        rows: (m, q) non-negative integers below `n`.
        n: the radix (number of vertices).

    Returns:
        (m,) int64 keys sum_j rows[:, j] n^(q-1-j) when n^q fits in int64, else (m,) keys of
        q * 8 big-endian bytes (NumPy orders void scalars by memcmp, which is lexicographic
        for big-endian unsigned integers).
    """
    m, q = rows.shape
    if max(n, 2) ** q <= _INT64_MAX:
        keys = np.zeros(m, np.int64)
        for j in range(q):
            keys = keys * max(n, 1) + rows[:, j]
        return keys
    big = np.ascontiguousarray(rows.astype(">u8"))
    return big.view(np.dtype((np.void, 8 * q))).ravel()


def canonical_rows(rows: np.ndarray, n: int) -> np.ndarray:
    """Sort each row, then sort the rows lexicographically and drop duplicates."""
    rows = np.sort(rows, axis=1)
    if rows.shape[0] == 0:
        return rows
    _, first = np.unique(row_keys(rows, n), return_index=True)
    return rows[first]


def lookup(table: np.ndarray, queries: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the query rows in a canonical table, and whether each was found.

    Args:
        table: (m, q) canonical (sorted, unique) rows.
        queries: (r, q) rows with sorted entries.
        n: the radix used for the keys.

    Returns:
        (r,) int64 positions (0 where not found) and an (r,) bool mask `found`.
    """
    if table.shape[0] == 0:
        return np.zeros(queries.shape[0], np.int64), np.zeros(queries.shape[0], bool)
    tk, qk = row_keys(table, n), row_keys(queries, n)
    pos = np.searchsorted(tk, qk)
    pos = np.minimum(pos, len(tk) - 1)
    return pos.astype(np.int64), tk[pos] == qk


def faces(rows: np.ndarray) -> np.ndarray:
    """All codimension-one faces: (m, q) rows -> (m, q, q - 1), face i deletes vertex i."""
    q = rows.shape[1]
    keep = np.array([[j for j in range(q) if j != i] for i in range(q)], dtype=np.int64)
    return rows[:, keep] if q > 1 else np.zeros((rows.shape[0], q, 0), rows.dtype)


def incidence(lower: np.ndarray, upper: np.ndarray, n: int) -> np.ndarray:
    """Index in `lower` of every face of every simplex of `upper`.

    Args:
        lower: (n_{k-1}, k) canonical table of (k-1)-simplices.
        upper: (n_k, k + 1) canonical table of k-simplices whose faces are all in `lower`.
        n: the number of vertices (key radix).

    Returns:
        (n_k, k + 1) int64: entry [s, i] is the row of `lower` equal to `upper[s]` with its
        i-th vertex deleted, whose boundary coefficient is (-1)^i.
    """
    m, q = upper.shape
    f = faces(upper).reshape(m * q, q - 1)
    pos, found = lookup(lower, f, n)
    if not np.all(found):
        raise AssertionError("incidence() needs every face of `upper` in `lower`")
    return pos.reshape(m, q)
