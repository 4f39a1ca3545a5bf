"""Periodic cells: general triclinic lattices, mixed periodicity, wrapping, exact minimum image.

Rows of `lattice_vectors` are the lattice vectors a_1, a_2, a_3 (the convention of ASE and
most MD codes): a Cartesian point is x = f @ L for fractional coordinates f.  `pbc[k]` says
whether the system repeats along a_k (ASE's `pbc`): a slab is ``pbc=(True, True, False)``,
a wire ``(False, False, True)``.  Along an open axis nothing is wrapped or imaged; the
lattice vector there only fixes the fractional frame.

The minimum image is exact for any cell.  On construction with a concrete lattice, the host

1. reduces the periodic lattice vectors (LLL, Lenstra, Lenstra & Lovasz, Math. Ann. 261, 515
   (1982), followed by greedy pairwise shortening), and
2. finds the Voronoi-relevant vectors of the periodic lattice by Voronoi's criterion: the
   relevant vectors are the shortest vectors r of the cosets r + 2 Lambda whose shortest
   vectors are only +-r (Conway & Sloane, *Sphere Packings, Lattices and Groups*, ch. 2 and
   ch. 21 sec. 1; at most 2 (2^k - 1) of them for a rank-k lattice).

`minimum_image` then rounds the coordinates in the reduced basis and walks by relevant
vectors while one shortens the vector (the "iterative slicer", Sommer, Feder & Shalvi, IEEE
Trans. Inf. Theory 55, 4 (2009)).  A vector that no relevant vector shortens lies in the
Voronoi cell of the origin, so the result is a shortest image, for cells of any skew.  Both
tables are small static integer tuples: cells whose lattices reduce alike share compiled
code, and `with_lattice` keeps them (one compile for a deforming cell).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._numerics import as_float_array, safe_norm, vsum
from .._validation import is_traced

_SLICER_STEPS = 64  # a cap; from the reduced-basis rounding it takes 0-3 steps in practice


def _as_lattice(x: ArrayLike) -> Array:
    lat = as_float_array(x)
    if is_traced(lat) and lat.ndim == 2 and lat.shape[0] == lat.shape[1]:
        # concrete lattices get a ValueError in __check_init__; traced ones fail at run time
        scale = jnp.prod(safe_norm(lat))
        lat = eqx.error_if(
            lat,
            ~(jnp.abs(jnp.linalg.det(lat)) > 1e-10 * scale),
            "PeriodicCell lattice_vectors are singular (the cell has zero volume)",
        )
    return lat


def _as_pbc(pbc, dim: int) -> tuple[bool, ...]:
    arr = np.asarray(pbc)
    if arr.dtype != bool or arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != dim):
        raise ValueError(
            f"pbc must be a bool or a sequence of {dim} bools (one per lattice vector), got {pbc!r}"
        )
    flags = tuple(bool(p) for p in np.broadcast_to(arr, (dim,)))
    if not any(flags):
        raise ValueError(
            "pbc has no periodic axis: a cell that repeats along no lattice vector is an open "
            "system, pass cell=None instead of a PeriodicCell"
        )
    return flags


# ---------------------------------------------------------------- host-side lattice tables


def _lll(basis: np.ndarray, delta: float = 0.99) -> np.ndarray:
    """Integer U (k x k, det +-1) with U @ basis LLL-reduced (rows are the vectors)."""
    k = basis.shape[0]
    u = np.eye(k, dtype=np.int64)
    b = basis.astype(np.float64).copy()

    def gram_schmidt(b):
        bs, mu = np.zeros_like(b), np.zeros((k, k))
        for i in range(k):
            bs[i] = b[i]
            for j in range(i):
                mu[i, j] = b[i] @ bs[j] / (bs[j] @ bs[j])
                bs[i] = bs[i] - mu[i, j] * bs[j]
        return bs, mu

    i, guard = 1, 0
    while i < k and guard < 10_000:
        guard += 1
        bs, mu = gram_schmidt(b)
        for j in range(i - 1, -1, -1):  # size reduction
            q = round(mu[i, j])
            if q:
                b[i] -= q * b[j]
                u[i] -= q * u[j]
                bs, mu = gram_schmidt(b)
        if bs[i] @ bs[i] >= (delta - mu[i, i - 1] ** 2) * (bs[i - 1] @ bs[i - 1]):
            i += 1
        else:  # Lovasz condition fails: swap
            b[[i - 1, i]] = b[[i, i - 1]]
            u[[i - 1, i]] = u[[i, i - 1]]
            i = max(i - 1, 1)
    # greedy: replace b_i by b_i +- b_j while that shortens it (reaches Minkowski-like bases)
    improved = True
    while improved and guard < 20_000:
        guard += 1
        improved = False
        for i, j in itertools.permutations(range(k), 2):
            for s in (1, -1):
                c = b[i] + s * b[j]
                if c @ c < (1 - 1e-12) * (b[i] @ b[i]):
                    b[i], u[i], improved = c, u[i] + s * u[j], True
    order = np.argsort(np.einsum("ij,ij->i", b, b), kind="stable")
    return u[order]


def _relevant_vectors(basis: np.ndarray) -> np.ndarray:
    """Integer coefficients (w.r.t. `basis`, reduced) of the Voronoi-relevant vectors.

    For each nonzero class c of Lambda / 2 Lambda the shortest vectors of c + 2 Lambda are
    found by enumeration; those within a relative 1e-9 of the class minimum are kept (a
    superset of the relevant vectors when there are ties, which the slicer tolerates).
    """
    k = basis.shape[0]
    dual = np.linalg.pinv(basis).T  # rows D_j with b_i . D_j = delta_ij
    widths = 1.0 / np.linalg.norm(dual, axis=1)
    out = []
    for c in itertools.product((0, 1), repeat=k):
        if not any(c):
            continue
        length = np.linalg.norm(np.asarray(c, np.float64) @ basis)
        # a vector m @ basis of length <= `length` has |m_j| <= length / w_j
        bound = np.floor(length / widths + 1e-9).astype(int)
        ranges = [
            [m for m in range(-bound[j] - 1, bound[j] + 2) if (m - c[j]) % 2 == 0] for j in range(k)
        ]
        coeffs = np.asarray(list(itertools.product(*ranges)), np.int64)
        sq = np.einsum("ij,ij->i", coeffs @ basis, coeffs @ basis)
        out.extend(coeffs[sq <= sq.min() * (1 + 1e-9)])
    return np.asarray(out, np.int64).reshape(-1, k)


def _tables(lattice: np.ndarray, pbc: tuple[bool, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(U, R): reduced lattice rows U @ L (identity on open axes) and relevant vectors R @ L,
    both integer."""
    d = lattice.shape[0]
    axes = [k for k in range(d) if pbc[k]]
    u_p = _lll(lattice[axes])
    reduced = u_p @ lattice[axes]
    rel_p = _relevant_vectors(reduced) @ u_p  # coefficients w.r.t. the original rows
    u = np.eye(d, dtype=np.int64)
    u[np.ix_(axes, axes)] = u_p
    rel = np.zeros((len(rel_p), d), np.int64)
    rel[:, axes] = rel_p
    return u, rel


def _default_tables(d: int, pbc: tuple[bool, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Tables for a lattice only known at trace time: the given basis and all its
    {-1, 0, 1} combinations (exact when the basis is Minkowski- or Selling-reduced)."""
    axes = [k for k in range(d) if pbc[k]]
    combos = [c for c in itertools.product((-1, 0, 1), repeat=len(axes)) if any(c)]
    rel = np.zeros((len(combos), d), np.int64)
    rel[:, axes] = np.asarray(combos, np.int64).reshape(-1, len(axes))
    return np.eye(d, dtype=np.int64), rel


class PeriodicCell(eqx.Module):
    """A periodic cell spanned by the rows of `lattice_vectors` (shape (d, d), d = 2 or 3).

    `pbc` (default True) is one bool per lattice vector, or one for all: whether the system
    repeats along it.  At least one axis must be periodic (an open system is `cell=None`).

    Left-handed lattices (negative determinant) are accepted: `volume` is |det L| and every
    operation works in fractional coordinates, which do not care about handedness.  Singular
    lattices (zero volume, or not finite) raise `ValueError` at construction.
    """

    lattice_vectors: Float[Array, "d d"]
    pbc: tuple[bool, ...] = eqx.field(static=True)
    # host-computed integer tables (static: hashable tuples, so gradients see only the lattice)
    _reduction: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    _relevant: tuple[tuple[int, ...], ...] = eqx.field(static=True)

    def __init__(self, lattice_vectors: Float[ArrayLike, "d d"], pbc: bool | Sequence = True):
        lattice = _as_lattice(lattice_vectors)
        shape = jnp.shape(lattice)
        if shape not in ((2, 2), (3, 3)):
            raise ValueError(
                f"PeriodicCell lattice_vectors must have shape (3, 3) or (2, 2) with one "
                f"lattice vector per row, got shape {shape}"
            )
        self.lattice_vectors = lattice
        self.pbc = _as_pbc(pbc, shape[0])
        if is_traced(lattice):
            u, rel = _default_tables(shape[0], self.pbc)
        else:
            _check_lattice(np.asarray(lattice, np.float64))
            u, rel = _tables(np.asarray(lattice, np.float64), self.pbc)
        self._reduction = tuple(tuple(int(v) for v in row) for row in u)
        self._relevant = tuple(tuple(int(v) for v in row) for row in rel)

    @property
    def dim(self) -> int:
        return self.lattice_vectors.shape[-1]

    @property
    def fully_periodic(self) -> bool:
        return all(self.pbc)

    @property
    def volume(self) -> Float[Array, ""]:
        """|det L| (area in 2D); differentiable and jit-safe."""
        return jnp.abs(jnp.linalg.det(self.lattice_vectors))

    @property
    def reciprocal_vectors(self) -> Float[Array, "d d"]:
        """Rows b_j with a_i . b_j = 2 pi delta_ij (the crystallographer's 2 pi convention)."""
        return 2 * jnp.pi * jnp.linalg.inv(self.lattice_vectors).T

    @property
    def perpendicular_widths(self) -> Float[Array, " d"]:
        """Distance between opposite faces along each reciprocal direction: 2 pi / |b_j|.

        A sphere of radius r fits in the cell without touching its own images iff
        2 r < min(perpendicular_widths).
        """
        return 2 * jnp.pi / safe_norm(self.reciprocal_vectors)

    @property
    def image_widths(self) -> Float[Array, " d"]:
        """Widths of the periodic lattice in its reduced basis (+inf along open axes).

        Within the span of the periodic lattice vectors, the distance between the opposite
        faces of the reduced cell along each of them: no nonzero lattice translation is
        shorter than the smallest.  So in the minimum-image convention a pair term of range
        `cutoff` sees at most one image of each atom when 2 cutoff < min(image_widths),
        whatever basis the cell was given in.
        """
        dual = _reduced_dual(self.lattice_vectors, self._reduction, self.pbc)
        return jnp.where(jnp.asarray(self.pbc), 1.0 / safe_norm(dual), jnp.inf)

    def with_lattice(self, lattice_vectors: Float[ArrayLike, "d d"]) -> PeriodicCell:
        """The same cell (pbc and minimum-image tables) with other lattice vectors.

        For a lattice that changes under `jit` (a cell relaxation): the tables found for the
        original lattice stay exact while the deformed lattice keeps the same relevant
        vectors, which mild strains do; rebuild with `PeriodicCell(...)` on concrete values
        after large ones.
        """
        lattice = _as_lattice(lattice_vectors)
        if jnp.shape(lattice) != jnp.shape(self.lattice_vectors):
            raise ValueError(
                f"lattice_vectors must have shape {jnp.shape(self.lattice_vectors)}, "
                f"got {jnp.shape(lattice)}"
            )
        return eqx.tree_at(lambda c: c.lattice_vectors, self, lattice)

    def reduced(self) -> PeriodicCell:
        """The same lattice (and pbc) spanned by a reduced basis: short, nearly orthogonal
        periodic lattice vectors (LLL, then greedy shortening); open axes are unchanged.

        Fractional coordinates and wrapped positions refer to the new basis.  Needs a
        concrete lattice (not traced).
        """
        if is_traced(self.lattice_vectors):
            raise ValueError("reduced() needs a concrete lattice, not a traced one")
        u = np.asarray(self._reduction, np.float64)
        return PeriodicCell(jnp.asarray(u @ np.asarray(self.lattice_vectors)), self.pbc)

    def to_fractional(self, x: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """Fractional coordinates f with x = f @ L."""
        x = as_float_array(x)
        return jnp.linalg.solve(self.lattice_vectors.T, x.reshape(-1, self.dim).T).T.reshape(
            x.shape
        )

    def to_cartesian(self, f: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """Cartesian coordinates f @ L."""
        return as_float_array(f) @ self.lattice_vectors

    def wrap_coordinates(self, x: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """Map points into the cell: fractional coordinates in [0, 1) along the periodic axes
        (open axes are left as they are).  Idempotent."""
        f = self.to_fractional(x)
        # Snap to the nearest integer within a few ulps first: a point on a face comes back
        # from to_fractional as -5e-17 or 1 - 1e-16, which would otherwise wrap to the
        # opposite face and back on every call (not idempotent).
        nearest = jnp.round(f)
        tol = 16 * jnp.finfo(f.dtype).eps * jnp.maximum(1.0, jnp.abs(f))
        g = jnp.where(jnp.abs(f - nearest) <= tol, nearest, f)
        # subtract whole lattice vectors only, so a wrapped point comes back bit for bit
        n = jnp.where(jnp.asarray(self.pbc), jnp.floor(g), 0.0)
        return as_float_array(x) - self.to_cartesian(n)

    def image_coefficients(self, displacement: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """Integer (as float) n with displacement - n @ L the minimum image; 0 on open axes.

        Not differentiable (piecewise constant); NaN in a displacement gives NaN.
        """
        d = jax.lax.stop_gradient(as_float_array(displacement))
        lattice = jax.lax.stop_gradient(self.lattice_vectors).astype(d.dtype)
        u = jnp.asarray(self._reduction, d.dtype)
        # coordinates in the reduced basis of the projection onto the periodic span
        project = _reduced_dual(lattice, self._reduction, self.pbc)
        rel_coeff = jnp.asarray(self._relevant, d.dtype)
        rel = rel_coeff @ lattice  # (m, d)

        def one(v):
            n = jnp.round(project @ v) @ u  # Babai rounding in the reduced basis
            x = v - n @ lattice

            def step(carry):
                x, n, _, it = carry
                cand = x[None, :] - rel
                sq = vsum(cand * cand)
                j = jnp.argmin(sq)
                better = sq[j] < vsum(x * x) * (1 - 1e-12)
                x = jnp.where(better, cand[j], x)
                n = jnp.where(better, n + rel_coeff[j], n)
                return x, n, better, it + 1

            def go(carry):
                return carry[2] & (carry[3] < _SLICER_STEPS)

            _, n, _, _ = jax.lax.while_loop(go, step, (x, n, jnp.asarray(True), 0))
            return n

        flat = d.reshape(-1, self.dim)
        return jax.vmap(one)(flat).reshape(d.shape)

    def minimum_image(self, displacement: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """The shortest periodic translate of each displacement vector (exact for any cell;
        only periodic axes translate).  Differentiable in the displacement and the lattice."""
        d = as_float_array(displacement)
        n = self.image_coefficients(d)
        return d - n @ self.lattice_vectors.astype(d.dtype)

    def minimum_image_distance(
        self, a: Float[ArrayLike, "... d"], b: Float[ArrayLike, "... d"]
    ) -> Float[Array, "..."]:
        """Distance between a and the nearest periodic image of b."""
        return safe_norm(self.minimum_image(as_float_array(b) - as_float_array(a)))


def _reduced_dual(lattice: Array, reduction, pbc) -> Array:
    """Rows D_k with b_i . D_k = delta_ik for the reduced periodic rows b_i = (U L)_i, within
    their span ((B B^T)^-1 B); rows of open axes are zero.  D @ v are v's coordinates."""
    periodic = jnp.asarray(pbc)
    basis = (jnp.asarray(reduction, lattice.dtype) @ lattice) * periodic[:, None]
    gram = basis @ basis.T + jnp.diag(~periodic).astype(lattice.dtype)
    return jnp.linalg.solve(gram, basis)


def _check_lattice(lat: np.ndarray) -> None:
    if not np.all(np.isfinite(lat)):
        raise ValueError("PeriodicCell lattice_vectors must be finite")
    scale = np.prod(np.linalg.norm(lat, axis=1))
    if scale == 0 or abs(np.linalg.det(lat)) <= 1e-10 * scale:
        raise ValueError(
            "PeriodicCell lattice_vectors are singular (the cell has zero volume): "
            f"det = {np.linalg.det(lat):.3g}"
        )
