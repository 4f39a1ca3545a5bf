"""`SimplicialComplex`: host-side combinatorics, JAX vertex positions, Hodge Laplacians."""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import sparse as jsparse
from jaxtyping import Array, ArrayLike, Float

from .._numerics import as_float_array, eps
from .._validation import check_value
from ._faces import canonical_rows, faces, incidence, lookup
from ._homology import betti_from_ranks, boundary_ranks, spanning_forest
from ._space import TopologicalSpace, check_concrete, check_field


class _Structure:
    """The combinatorial part of a complex: canonical simplex tables, read-only and hashable.

    It is a static field of `SimplicialComplex`, so it lives in the pytree structure: two
    complexes with equal tables share compiled code, different tables retrace.
    """

    __slots__ = ("_hash", "n_vertices", "tables")

    def __init__(self, n_vertices: int, tables: list[np.ndarray]):
        frozen = []
        for t in tables:
            t = np.ascontiguousarray(t, dtype=np.int64)
            t.setflags(write=False)
            frozen.append(t)
        self.n_vertices = int(n_vertices)
        self.tables = tuple(frozen)
        self._hash = hash((self.n_vertices, *((t.shape, t.tobytes()) for t in self.tables)))

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, _Structure)
            and self._hash == other._hash
            and self.n_vertices == other.n_vertices
            and len(self.tables) == len(other.tables)
            and all(np.array_equal(a, b) for a, b in zip(self.tables, other.tables, strict=True))
        )

    def __repr__(self) -> str:
        return f"_Structure(f_vector={tuple(len(t) for t in self.tables)})"


def _check_dimension(k, name: str = "k") -> int:
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 0:
        raise ValueError(f"{name} must be a non-negative int (a simplex dimension), got {k!r}")
    return int(k)


def _as_table(value, k: int, n: int) -> np.ndarray:
    """Validate `simplices[k]` and return its canonical (m, k + 1) table."""
    name = f"simplices[{k}]"
    check_concrete(value, name)
    arr = np.asarray(value)
    if arr.size == 0:
        return np.zeros((0, k + 1), np.int64)
    if arr.dtype == bool or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer vertex indices, got dtype {arr.dtype}")
    if k == 0 and arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != k + 1:
        want = "(m,) or (m, 1)" if k == 0 else f"(m, {k + 1})"
        raise ValueError(
            f"{name} must have shape {want} (a {k}-simplex has {k + 1} vertices), "
            f"got shape {arr.shape}"
        )
    arr = arr.astype(np.int64)
    bad = (arr < 0) | (arr >= n)
    if np.any(bad):
        row = int(np.argmax(bad.any(axis=1)))
        raise ValueError(
            f"{name} row {row} = {arr[row].tolist()} has a vertex index outside [0, {n}) "
            f"(vertices has {n} rows)"
        )
    srt = np.sort(arr, axis=1)
    rep = np.any(srt[:, 1:] == srt[:, :-1], axis=1)
    if np.any(rep):
        row = int(np.argmax(rep))
        raise ValueError(
            f"{name} row {row} = {arr[row].tolist()} repeats a vertex (a {k}-simplex needs "
            f"{k + 1} distinct vertices)"
        )
    return canonical_rows(srt, n)


def _close(tables: dict[int, np.ndarray], n: int, closure: str) -> list[np.ndarray]:
    """Apply the face-closure policy and return the tables 0..top (top = last non-empty)."""
    top = max((k for k, t in tables.items() if len(t)), default=-1)
    if 0 not in tables:
        tables[0] = np.arange(n, dtype=np.int64)[:, None]
    top = max(top, 0 if len(tables[0]) else -1)
    out = [tables.get(k, np.zeros((0, k + 1), np.int64)) for k in range(top + 1)]
    for k in range(top, 0, -1):
        if len(out[k]) == 0:
            continue
        f = faces(out[k]).reshape(-1, k)
        if closure == "add":
            out[k - 1] = canonical_rows(np.concatenate([out[k - 1], f]), n)
            continue
        _, found = lookup(out[k - 1], f, n)
        if not np.all(found):
            i = int(np.argmin(found))
            raise ValueError(
                f"simplices[{k}] row {out[k][i // (k + 1)].tolist()} has the face "
                f"{f[i].tolist()}, which is missing from simplices[{k - 1}] (closure='reject' "
                "requires every face to be listed; closure='add' adds missing faces)"
            )
    return out


def _simplex_volume(x: Float[Array, "q d"]) -> Float[Array, ""]:
    """k-volume of one simplex with q = k + 1 vertices: sqrt(det G) / k!, G the Gram matrix
    of its edge vectors from x_0 (Stein, *Amer. Math. Monthly* 73, 1966, 299)."""
    k = x.shape[0] - 1
    if k == 0:
        return jnp.ones((), x.dtype)
    e = x[1:] - x[0][None, :]
    det = jnp.linalg.det(e @ e.T)
    # double where: sqrt has an infinite derivative at a degenerate (det = 0) simplex
    tiny = eps(x.dtype) ** 2
    ok = det > tiny
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, det, 1.0)), 0.0) / math.factorial(k)


class SimplicialComplex(TopologicalSpace):
    """A finite abstract simplicial complex with vertex positions.

    Args:
        vertices: (n, d) vertex positions, a differentiable leaf (integers become floats).
        simplices: dict {k: integer array} of k-simplices, shape (m, k + 1) ((m,) allowed
            for k = 0), vertex indices into `vertices`.  Rows are sorted and de-duplicated.
            If key 0 is absent every row of `vertices` is a 0-simplex.
        closure: "add" (default) adds every missing face of every simplex; "reject" raises
            `ValueError` naming the first simplex with a face that is not listed.

    The combinatorial structure is static host-side NumPy (sorted tables in a static field);
    integer invariants (Betti numbers, Euler characteristic) are computed on the host and
    returned as Python ints.  Matrices (boundary, Hodge Laplacian) are JAX arrays, and
    geometry-weighted ones are differentiable in `vertices`.
    """

    vertices: Float[Array, "n d"]
    structure: _Structure = eqx.field(static=True)

    def __init__(
        self,
        vertices: ArrayLike,
        simplices: Mapping[int, ArrayLike] | None = None,
        closure: str = "add",
    ):
        x = as_float_array(vertices)
        if x.ndim != 2:
            raise ValueError(f"vertices must have shape (n, d), got shape {tuple(x.shape)}")
        n = x.shape[0]
        if isinstance(simplices, _Structure):  # internal: already canonical and closed
            if simplices.n_vertices != n:
                raise ValueError(f"vertices must have {simplices.n_vertices} rows, got {n}")
            self.vertices, self.structure = x, simplices
            return
        if closure not in ("add", "reject"):
            raise ValueError(f"closure must be 'add' or 'reject', got {closure!r}")
        if simplices is None:
            simplices = {}
        if not isinstance(simplices, Mapping):
            raise ValueError(
                "simplices must be a dict {dimension k: (m, k + 1) integer array}, got "
                f"{type(simplices).__name__}"
            )
        tables = {}
        for k, value in simplices.items():
            k = _check_dimension(k, "simplices keys")
            tables[k] = _as_table(value, k, n)
        self.vertices = x
        self.structure = _Structure(n, _close(tables, n, closure))

    @classmethod
    def _from_canonical(cls, vertices: Array, tables: list[np.ndarray]) -> SimplicialComplex:
        while tables and len(tables[-1]) == 0:
            tables = tables[:-1]
        return cls(vertices, _Structure(vertices.shape[0], tables))

    @classmethod
    def from_vietoris_rips(
        cls, points: ArrayLike, max_edge_length: float, max_dim: int = 2
    ) -> SimplicialComplex:
        """The Vietoris-Rips complex of a point cloud; see `vietoris_rips`."""
        from ._rips import vietoris_rips

        return vietoris_rips(points, max_edge_length, max_dim)

    # -- combinatorics (host-side) ------------------------------------------------------

    @property
    def dim(self) -> int:
        """The dimension: the largest k with a k-simplex (-1 for the empty complex)."""
        return len(self.structure.tables) - 1

    @property
    def simplices(self) -> dict[int, np.ndarray]:
        """The canonical tables {k: (n_k, k + 1) read-only int64}, rows lexicographic."""
        return dict(enumerate(self.structure.tables))

    def f_vector(self) -> tuple[int, ...]:
        """(n_0, ..., n_dim): the number of simplices of each dimension."""
        return tuple(len(t) for t in self.structure.tables)

    def euler_characteristic(self) -> int:
        """chi = sum_k (-1)^k n_k (Hatcher 2002, Thm. 2.44: also sum_k (-1)^k beta_k)."""
        return int(sum((-1) ** k * n for k, n in enumerate(self.f_vector())))

    def n_connected_components(self) -> int:
        """The number of connected components (a spanning forest of the 1-skeleton)."""
        tables = self.structure.tables
        if len(tables) == 0:
            return 0
        if len(tables) == 1:
            return len(tables[0])
        ends = incidence(tables[0], tables[1], self.structure.n_vertices)
        return spanning_forest(ends, len(tables[0]))[0]

    def compute_betti_numbers(self, field: int = 0) -> tuple[int, ...]:
        """Betti numbers beta_0 .. beta_dim, exact over Q or Z/p.

        beta_k = n_k - rank d_k - rank d_{k+1}, ranks by exact elimination modulo a prime
        (see `_homology`).  For Z/p (`field` = p) the result is exact.  For Q (`field` = 0)
        the ranks are computed modulo p = 2^31 - 1; rank_p(d) = rank_Q(d) unless p divides an
        invariant factor of d, i.e. unless the integral homology has p-torsion in degree
        k - 1 or k.  This cannot happen when every invariant factor is below p, which holds
        whenever (k + 1)^(rank d_k / 2) < 2^31 - 1 (Hadamard's bound on the minors); for
        larger complexes it would need a torsion coefficient divisible by 2147483647.

        Args:
            field: 0 (the rationals) or a prime p.

        Returns:
            A tuple of dim + 1 Python ints (empty for the empty complex).
        """
        p = check_field(field)
        tables = list(self.structure.tables)
        ranks = boundary_ranks(tables, self.structure.n_vertices, p)
        return betti_from_ranks(self.f_vector(), ranks)

    # -- matrices (JAX) -------------------------------------------------------------------

    def _boundary_entries(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
        tables = self.structure.tables
        n_lo = len(tables[k - 1]) if 1 <= k <= len(tables) else 0
        n_k = len(tables[k]) if k < len(tables) else 0
        if k == 0 or n_k == 0:
            empty = np.zeros(0, np.int64)
            return empty, empty, np.zeros(0), (n_lo, n_k)
        fi = incidence(tables[k - 1], tables[k], self.structure.n_vertices)
        rows = fi.ravel()
        cols = np.repeat(np.arange(n_k), k + 1)
        signs = np.tile(np.where(np.arange(k + 1) % 2 == 0, 1.0, -1.0), n_k)
        return rows, cols, signs, (n_lo, n_k)

    def boundary_matrix(self, k: int, sparse: bool = False) -> Float[Array, "n_km1 n_k"]:
        """The oriented boundary matrix d_k: C_k -> C_{k-1}.

        Column j is the boundary of the j-th k-simplex [v_0 < ... < v_k] (rows and columns in
        the order of `simplices`): sum_i (-1)^i [v_0, ..., v_i-hat, ..., v_k] (Hatcher 2002,
        Sec. 2.1).  d_0 is the zero map to C_{-1} = 0, of shape (0, n_0).

        Args:
            k: the dimension (>= 0).
            sparse: return a `jax.experimental.sparse.BCOO` instead of a dense array.

        Returns:
            (n_{k-1}, n_k) with entries in {-1, 0, 1}, in the dtype of `vertices`.
        """
        k = _check_dimension(k)
        rows, cols, signs, shape = self._boundary_entries(k)
        dtype = self.vertices.dtype
        if sparse:
            idx = jnp.asarray(np.stack([rows, cols], axis=1).astype(np.int32))
            return jsparse.BCOO((jnp.asarray(signs, dtype), idx), shape=shape)
        dense = np.zeros(shape)
        dense[rows, cols] = signs
        return jnp.asarray(dense, dtype)

    def simplex_volumes(self, k: int) -> Float[Array, " n_k"]:
        """The k-dimensional volume of every k-simplex (1 for vertices), differentiable.

        vol = sqrt(det(E E^T)) / k!, E the (k, d) edge vectors from the first vertex (the
        Gram-determinant formula; Stein 1966).  Degenerate simplices get 0 with a finite
        (zero) gradient.
        """
        k = _check_dimension(k)
        if k >= len(self.structure.tables):
            return jnp.zeros((0,), self.vertices.dtype)
        return _volumes(self.vertices, jnp.asarray(self.structure.tables[k]))

    def _weights(self, weights, j: int) -> Array:
        n_j = len(self.structure.tables[j]) if j < len(self.structure.tables) else 0
        dtype = self.vertices.dtype
        if weights is None or (isinstance(weights, Mapping) and j not in weights):
            return jnp.ones((n_j,), dtype)
        if isinstance(weights, str):
            return self.simplex_volumes(j)
        w = jnp.asarray(weights[j], dtype)
        if w.shape != (n_j,):
            raise ValueError(f"weights[{j}] must have shape ({n_j},), got {w.shape}")
        return check_value(w, lambda a: a > 0, f"weights[{j}]", "positive")

    def hodge_laplacian(
        self, k: int, weights: Mapping[int, ArrayLike] | str | None = None
    ) -> Float[Array, "n_k n_k"]:
        """The (weighted) Hodge Laplacian L_k on k-chains, symmetric positive semi-definite.

        Unweighted: L_k = d_k^T d_k + d_{k+1} d_{k+1}^T (Eckmann 1944; Lim, *Hodge Laplacians
        on graphs*, SIAM Review 62, 2020, eq. (4.5)); dim ker L_k = beta_k over R.  With
        positive weights W_j = diag(w_j) on the j-simplices,

            L_k = W_k^1/2 d_k^T W_{k-1}^-1 d_k W_k^1/2
                + W_k^-1/2 d_{k+1} W_{k+1} d_{k+1}^T W_k^-1/2,

        the operator d_k^* d_k + d_{k+1} d_{k+1}^* of Lim (2020, Sec. 5) for the inner
        products `<x, y>_j = x^T W_j^-1 y`, conjugated by W_k^1/2 to be symmetric.  It has the
        same kernel dimension; w_0 = degree, w_1 = 1 gives the normalised graph Laplacian.

        Args:
            k: the dimension (>= 0).
            weights: None (all ones), "volume" (w_j = `simplex_volumes(j)`, differentiable in
                `vertices`), or a dict {j: (n_j,) positive weights}; missing j default to 1.

        Returns:
            (n_k, n_k) in the dtype of `vertices`.
        """
        k = _check_dimension(k)
        if isinstance(weights, str):
            if weights != "volume":
                raise ValueError(f"weights must be None, 'volume' or a dict, got {weights!r}")
            return _hodge_volume(self, k)
        if weights is not None and not isinstance(weights, Mapping):
            raise ValueError(f"weights must be None, 'volume' or a dict, got {weights!r}")
        w = {j: self._weights(weights, j) for j in (k - 1, k, k + 1) if j >= 0}
        return _hodge(self, k, w)


def _hodge_impl(sc: SimplicialComplex, k: int, w: dict[int, Array]) -> Array:
    s = jnp.sqrt(w[k])
    up_b = sc.boundary_matrix(k + 1)
    lap = ((up_b * w[k + 1][None, :]) @ up_b.T) / (s[:, None] * s[None, :])
    if k >= 1:
        down_b = sc.boundary_matrix(k)
        down = down_b.T @ (down_b / w[k - 1][:, None])
        lap = lap + down * (s[:, None] * s[None, :])
    return lap


# jitted once per (structure, k): the boundary matrices become compile-time constants, and
# eager use no longer dispatches a dozen small ops per call
_hodge = jax.jit(_hodge_impl, static_argnums=1)


@functools.partial(jax.jit, static_argnums=1)
def _hodge_volume(sc: SimplicialComplex, k: int) -> Array:
    w = {j: sc.simplex_volumes(j) for j in (k - 1, k, k + 1) if j >= 0}
    return _hodge_impl(sc, k, w)


@jax.jit
def _volumes(x: Array, idx: Array) -> Array:
    return jax.vmap(_simplex_volume)(x[idx])
