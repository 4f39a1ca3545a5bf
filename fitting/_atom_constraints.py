"""Constraints on atoms during a relaxation, applied by projection (never by silent clipping).

Each constraint follows the adjust-positions / adjust-forces split of ASE's constraint
classes, written as jittable maps on whole arrays:

- `project_positions(x, ctx)` maps positions onto (or toward) the feasible set;
- `project_forces(x, f, ctx)` removes the force components that would leave it or move
  something fixed (an orthogonal projection onto the tangent space for equalities, onto the
  cone of admissible directions for active inequalities);
- `violation(x, ctx)` is a non-negative scalar in length units, zero when the constraint
  holds exactly.  `relax` requires every violation <= its `constraint_tol` at the end.

Projections use the Euclidean metric on all coordinates (an optimiser's metric, not the mass
metric of molecular dynamics), so the projected force is the projected gradient whose norm
is the KKT residual that `fmax` tests (Nocedal & Wright, *Numerical Optimization*, 2nd ed.,
sec. 12.3 and 16.7).  Atoms frozen by `FixAtoms` are excluded from every other constraint's
corrections through `ctx.free`, so fixed atoms compose exactly with bonds, walls and the
centre of mass.

| constraint | set | position projection |
|---|---|---|
| `FixAtoms(indices)` | x_a = x_a(start) | restore (exact) |
| `FixCenterOfMass()` | sum m x = sum m x(start) | closed form (linear) |
| `FixBondLengths(pairs, lengths)` | abs(x_j - x_i) = L | Gauss-Newton on the bond manifold |
| `KeepInside(geometry, margin)` | d(x_a) <= -margin | per-atom QP over the active faces |
| `KeepOutside(geometry, margin)` | d(x_a) >= margin | (box: clipping; see `AbstractWall`) |
| `MinimumDistance(distance)` | abs(x_a - x_b) >= d_min | push violating pairs apart |
"""

from __future__ import annotations

import abc
import itertools
from collections.abc import Callable
from typing import ClassVar, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from opifex.geometry import (
    AbstractGeometry,
    BallUnion,
    Cylinder,
    Difference,
    Intersection,
    Posed,
    Scaled,
    Tagged,
    Union,
)
from opifex.geometry._numerics import as_float_array, eps, safe_norm, safe_normalize, vdot
from opifex.geometry.molecular import PeriodicCell
from opifex.geometry.shapes import AbstractBox
from opifex.geometry.shapes._axisymmetric import _axial_radial

from .energies._base import check_indices

# iteration budgets of the nonlinear projections (each stops early once converged)
_BOND_NEWTON_STEPS = 20
_WALL_STEPS = 32  # sequential-QP steps of a wall's position projection (stops once converged)
_PAIR_STEPS = 50
_PAIR_FORCE_STEPS = 500  # dual steps of MinimumDistance's force projection (a cap)


class AtomContext(NamedTuple):
    """What every constraint may read besides the current positions.

    reference: (n, d) positions at the start of the relaxation (targets of `FixAtoms`,
        default lengths of `FixBondLengths`, the centre of mass of `FixCenterOfMass`).
    masses: (n,) atomic masses.
    free: (n,) False for atoms frozen by a `FixAtoms` constraint.
    cell: the `PeriodicCell` of a periodic system (minimum images), or None.
    tol: scalar constraint tolerance (length units) that violations are judged against.
    active: scalar band (length units, a few ulps of the coordinates) within which an
        inequality counts as active.  It is far below `tol` on purpose: an atom that is
        1e-7 short of a wall it is pushed against must not count as blocked, or the
        optimiser would stop it there instead of letting the projection put it on the wall.
    """

    reference: Float[Array, "n d"]
    masses: Float[Array, " n"]
    free: Bool[Array, " n"]
    cell: PeriodicCell | None
    tol: Float[Array, ""]
    active: Float[Array, ""]


def _indices(name: str):
    def convert(x) -> Array:
        arr = np.asarray(x)
        if arr.ndim == 0:
            arr = arr[None]
        if arr.size == 0:
            arr = arr.astype(np.int32)
        if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"{name} must be a 1D sequence of atom indices, got {x!r}")
        if len(np.unique(arr)) != arr.size:
            raise ValueError(f"{name} must not repeat an atom, got {arr.tolist()}")
        return jnp.asarray(arr, jnp.int32)

    return convert


def _optional_indices(name: str):
    convert = _indices(name)
    return lambda x: None if x is None else convert(x)


def _check_range(idx: Array | None, n_atoms: int, name: str) -> None:
    if idx is not None:
        check_indices(idx, n_atoms, name)


def _mask(idx: Array | None, n: int) -> Array:
    if idx is None:
        return jnp.ones(n, bool)
    return jnp.zeros(n, bool).at[idx].set(True)


def _minimum_image(disp: Array, cell: PeriodicCell | None) -> Array:
    return disp if cell is None else cell.minimum_image(disp)


def _nonnegative_scalar(name: str):
    def convert(x) -> Array:
        arr = as_float_array(x)
        if arr.shape != ():
            raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
        if not isinstance(arr, jax.core.Tracer) and not bool(arr >= 0):
            raise ValueError(f"{name} must be >= 0, got {float(arr)}")
        return arr

    return convert


class AbstractAtomConstraint(eqx.Module):
    """A constraint on atomic positions, enforced by projection during `relax`."""

    @abc.abstractmethod
    def check(self, n_atoms: int, dim: int) -> None:
        """Raise `ValueError` when the constraint does not fit `n_atoms` atoms in `dim` D."""

    @abc.abstractmethod
    def project_positions(self, x: Float[Array, "n d"], ctx: AtomContext) -> Float[Array, "n d"]:
        """Positions moved onto (toward) the feasible set."""

    @abc.abstractmethod
    def project_forces(
        self, x: Float[Array, "n d"], f: Float[Array, "n d"], ctx: AtomContext
    ) -> Float[Array, "n d"]:
        """Forces with the components that would violate the constraint at `x` removed."""

    @abc.abstractmethod
    def violation(self, x: Float[Array, "n d"], ctx: AtomContext) -> Float[Array, ""]:
        """How far `x` is from satisfying the constraint (>= 0, length units)."""

    def project_direction(
        self,
        x: Float[Array, "n d"],
        v: Float[Array, "n d"],
        f: Float[Array, "n d"],
        ctx: AtomContext,
    ) -> Float[Array, "n d"]:
        """A step direction v made admissible at `x`, knowing the unprojected forces f there.

        By default the force projection applied to v (exact for equalities, whose tangent
        space does not depend on a sign).  Inequalities override it: see `AbstractWall`.
        """
        del f
        return self.project_forces(x, v, ctx)

    def active_signature(
        self, x: Float[Array, "n d"], f: Float[Array, "n d"], ctx: AtomContext
    ) -> Array:
        """(n,) uint32 codes of the inequalities that bind each atom at `x` under the
        unprojected forces f (equal codes: the same binding set), which
        `LBFGS(restart_on_active_change=True)` watches.  Zero for constraints without an
        active set."""
        del f, ctx
        return jnp.zeros(x.shape[0], jnp.uint32)


class FixAtoms(AbstractAtomConstraint):
    """Atoms `indices` keep their starting positions bit for bit (zero force, restored)."""

    indices: Int[Array, " k"] = eqx.field(converter=_indices("FixAtoms indices"))

    def check(self, n_atoms, dim):
        _check_range(self.indices, n_atoms, "FixAtoms indices")

    def fixed_mask(self, n: int) -> Bool[Array, " n"]:
        """(n,) True for the fixed atoms."""
        return _mask(self.indices, n)

    def project_positions(self, x, ctx):
        return jnp.where(self.fixed_mask(x.shape[0])[:, None], ctx.reference, x)

    def project_forces(self, x, f, ctx):
        return jnp.where(self.fixed_mask(x.shape[0])[:, None], 0.0, f)

    def violation(self, x, ctx):
        moved = safe_norm(x - ctx.reference)
        return jnp.max(jnp.where(self.fixed_mask(x.shape[0]), moved, 0.0))


class FixCenterOfMass(AbstractAtomConstraint):
    """The mass-weighted centre sum(m x) / sum(m) keeps its starting value.

    Euclidean projections onto the linear set {sum_a m_a x_a = c} (moving free atoms only,
    w_a = m_a [a free]): x <- x - w (sum m x - c) / sum(w m), f <- f - w (sum w f) / sum(w^2).
    The projected force has sum m_a f_a = 0, which is the condition for a steepest-descent
    step not to move the centre of mass (ASE's FixCom removes the net force instead, which is
    the same only for equal masses).
    """

    def check(self, n_atoms, dim):
        pass

    def project_positions(self, x, ctx):
        m = ctx.masses
        w = jnp.where(ctx.free, m, 0.0)
        excess = jnp.sum(m[:, None] * (x - ctx.reference), axis=0)
        denom = jnp.maximum(jnp.sum(w * m), jnp.finfo(x.dtype).tiny)
        return x - w[:, None] * (excess / denom)[None, :]

    def project_forces(self, x, f, ctx):
        w = jnp.where(ctx.free, ctx.masses, 0.0)
        denom = jnp.maximum(jnp.sum(w * w), jnp.finfo(x.dtype).tiny)
        return f - w[:, None] * (jnp.sum(w[:, None] * f, axis=0) / denom)[None, :]

    def violation(self, x, ctx):
        m = ctx.masses
        return safe_norm(jnp.sum(m[:, None] * (x - ctx.reference), axis=0) / jnp.sum(m))


def _as_pairs(x) -> Array:
    arr = np.asarray(x)
    if arr.size == 0 or arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(
            f"FixBondLengths pairs must have shape (k, 2) with k >= 1, got shape {arr.shape}"
        )
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"FixBondLengths pairs must be integers, got dtype {arr.dtype}")
    if np.any(arr[:, 0] == arr[:, 1]):
        raise ValueError("FixBondLengths pairs must join two different atoms")
    return jnp.asarray(arr, jnp.int32)


def _optional_lengths(x):
    return None if x is None else as_float_array(x)


class FixBondLengths(AbstractAtomConstraint):
    """Distances abs(x_j - x_i) for `pairs` (k, 2) fixed at `lengths` (k,) (None: the start's).

    In a periodic cell the image of each pair is the minimum image at the start, then kept.

    Positions are projected onto the constraint manifold by Gauss-Newton steps
    x <- x - G^T (G G^T)^+ (|r| - L), with G the (k, n d) Jacobian of the bond lengths (rows
    u_b at j and -u_b at i, free atoms only): the matrix form of SHAKE's iteration (Ryckaert,
    Ciccotti & Berendsen, J. Comput. Phys. 23, 327 (1977)), converging quadratically and
    exact after one step for an isolated bond.  Forces are projected onto the tangent space,
    f <- f - G^T (G G^T)^+ G f (RATTLE's velocity condition, Andersen, J. Comput. Phys. 52,
    24 (1983)).  G G^T is a dense (k, k) matrix: meant for up to a few hundred bonds.
    """

    pairs: Int[Array, "k 2"] = eqx.field(converter=_as_pairs)
    lengths: Float[Array, " k"] | None = eqx.field(default=None, converter=_optional_lengths)

    def __check_init__(self):
        if self.lengths is not None:
            k = self.pairs.shape[0]
            if self.lengths.shape != (k,):
                raise ValueError(
                    f"FixBondLengths lengths must have shape ({k},), got {self.lengths.shape}"
                )
            if not isinstance(self.lengths, jax.core.Tracer) and not np.all(
                np.asarray(self.lengths) > 0
            ):
                raise ValueError("FixBondLengths lengths must be positive")

    def check(self, n_atoms, dim):
        _check_range(self.pairs.ravel(), n_atoms, "FixBondLengths pairs")

    def _vectors(self, x, ctx):
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        r = x[j] - x[i]
        if ctx.cell is not None:
            r0 = ctx.reference[j] - ctx.reference[i]
            r = r + (_minimum_image(r0, ctx.cell) - r0)
        return r

    def _targets(self, ctx):
        if self.lengths is not None:
            return self.lengths.astype(ctx.reference.dtype)
        return safe_norm(self._vectors(ctx.reference, ctx))

    def _weights(self, ctx):
        """Incidence weights (k, 2): -1 at i, +1 at j, 0 where the atom is frozen."""
        free = ctx.free.astype(ctx.reference.dtype)
        return jnp.stack([-free[self.pairs[:, 0]], free[self.pairs[:, 1]]], axis=1)

    def _gram(self, u, ctx):
        """G G^T without forming G: (B B^T)_bc (u_b . u_c), B the weighted incidence."""
        w = self._weights(ctx)
        a, b = self.pairs, self.pairs
        same = (a[:, None, :, None] == b[None, :, None, :]).astype(u.dtype)  # (k, k, 2, 2)
        bbt = jnp.einsum("bp,cq,bcpq->bc", w, w, same)
        return bbt * (u @ u.T)

    def _apply_transpose(self, lam, u, ctx, n):
        """G^T lam as an (n, d) array (scatter-add of +-lam_b u_b onto the bond's atoms)."""
        w = self._weights(ctx)
        out = jnp.zeros((n, u.shape[1]), u.dtype)
        out = out.at[self.pairs[:, 0]].add((w[:, 0] * lam)[:, None] * u)
        return out.at[self.pairs[:, 1]].add((w[:, 1] * lam)[:, None] * u)

    def _apply(self, v, u, ctx):
        """G v: (k,) bond-length rates for the (n, d) displacement field v."""
        w = self._weights(ctx)
        vi, vj = v[self.pairs[:, 0]], v[self.pairs[:, 1]]
        return w[:, 1] * vdot(vj, u) + w[:, 0] * vdot(vi, u)

    def project_positions(self, x, ctx):
        target = self._targets(ctx)
        stop = 8 * eps(x.dtype) * jnp.maximum(jnp.max(target), 1.0)

        def gap(x):
            r = self._vectors(x, ctx)
            return r, safe_norm(r) - target

        def cond(carry):
            x, it = carry
            return (it < _BOND_NEWTON_STEPS) & (jnp.max(jnp.abs(gap(x)[1])) > stop)

        def body(carry):
            x, it = carry
            r, g = gap(x)
            u = safe_normalize(r)
            lam = jnp.linalg.pinv(self._gram(u, ctx), hermitian=True) @ g
            return x - self._apply_transpose(lam, u, ctx, x.shape[0]), it + 1

        return jax.lax.while_loop(cond, body, (x, jnp.int32(0)))[0]

    def project_forces(self, x, f, ctx):
        u = safe_normalize(self._vectors(x, ctx))
        lam = jnp.linalg.pinv(self._gram(u, ctx), hermitian=True) @ self._apply(f, u, ctx)
        return f - self._apply_transpose(lam, u, ctx, x.shape[0])

    def violation(self, x, ctx):
        return jnp.max(jnp.abs(safe_norm(self._vectors(x, ctx)) - self._targets(ctx)))


def FixBondLength(i: int, j: int, length: float | None = None) -> FixBondLengths:
    """One fixed distance abs(x_j - x_i) (at `length`, or its starting value): a
    `FixBondLengths` with one pair."""
    return FixBondLengths([[i, j]], None if length is None else [length])


# ---------------------------------------------------------------- walls


# A wall's feasible set, per atom, is a finite union of intersections ("clauses") of smooth
# pieces {h_j(p) <= 0}: disjunctive normal form over the tree's leaves, built once at trace
# time by `_wall_program`.  Past this many clauses a subtree is kept as one piece (its SDF).
_MAX_CLAUSES = 64
_PUSH = 1.0  # binding walls: a step's component into them, relative to its face part


class _WallProgram(NamedTuple):
    """A wall's set as pieces (see `_wall_program`); everything but `pieces` is static."""

    pieces: Callable  # (p (d,), margin) -> (k,) values h_j
    clauses: tuple[tuple[int, ...], ...]
    size: int  # k
    orthogonal: bool  # one clause whose pieces have orthogonal normals wherever all are defined


def _wall_program(geometry: AbstractGeometry, sign: float) -> _WallProgram:
    """The pieces of {sign d(p) + margin <= 0}, d the geometry's SDF.

    `pieces(p, margin)` returns the (k,) values h_j at one point p (length units, unit
    gradient on the boundary); the feasible set is the union over `clauses` (tuples of piece
    indices) of the intersection of {h_j <= 0} over the clause.  The recursion follows the
    tree's set logic (the margin moves down to the leaves because min and max commute with
    adding a constant, and a scaling by s divides it by s):

    - a sharp union is a min of SDFs: inside it (sign +1) a union of clauses, outside it
      (sign -1) an intersection; an intersection (max) the other way round; a difference
      max(a, -b) is a with the same sign and b with the opposite one (De Morgan);
    - inside a box (sign +1, margin >= 0) the set {box_sdf <= -margin} is the intersection of
      the slabs {q_i + margin <= 0}, q = |p - c| - h (the box's SDF is max_i q_i there), one
      piece per axis; a capped cylinder is the same in (rho - radius, |h| - height / 2);
    - outside a `BallUnion` the balls' exteriors are intersected, inside them united;
    - any other geometry (smooth primitives, the outside of a box, smooth blends, ...) is one
      piece sign d + margin, exact where d's level set is smooth: the outside of a box with a
      margin is a rounded box, smooth; with margin 0 its edges are reflex (see `KeepOutside`).

    A box's pieces (and a cylinder's) have orthogonal normals, rigid motions and scalings
    keep them so, and then every QP separates by piece (`_nearest`'s closed form).
    """

    def single(g):
        return _WallProgram(lambda p, m: (sign * g._sdf(p) + m)[None], ((0,),), 1, True)

    if isinstance(geometry, Tagged):
        return _wall_program(geometry.shape, sign)
    if isinstance(geometry, Posed):
        inner = _wall_program(geometry.shape, sign)
        return inner._replace(pieces=lambda p, m: inner.pieces(geometry._to_local(p), m))
    if isinstance(geometry, Scaled):
        inner = _wall_program(geometry.shape, sign)
        s = geometry.factor
        return inner._replace(pieces=lambda p, m: s * inner.pieces(p / s, m / s))
    if isinstance(geometry, Union | Intersection | Difference):
        a = _wall_program(geometry.a, sign)
        b = _wall_program(geometry.b, -sign if isinstance(geometry, Difference) else sign)
        cb = tuple(tuple(j + a.size for j in c) for c in b.clauses)
        if isinstance(geometry, Union) == (sign < 0):  # an intersection of the two sets
            clauses = tuple(ca + c for ca in a.clauses for c in cb)
        else:
            clauses = a.clauses + cb
        if len(clauses) > _MAX_CLAUSES:
            return single(geometry)

        def both(p, m):
            return jnp.concatenate([a.pieces(p, m), b.pieces(p, m)])

        return _WallProgram(both, clauses, a.size + b.size, False)
    if isinstance(geometry, AbstractBox) and sign > 0:
        d = geometry.dim

        def faces(p, m):
            # |q_i| - h_i: the nearer of the two faces normal to axis i (the other one is
            # 2 (h_i - margin) away from the set; the kink at q_i = 0 is as far inside)
            return jnp.abs(p - geometry.center) - geometry.half_size + m

        return _WallProgram(faces, (tuple(range(d)),), d, True)
    if isinstance(geometry, Cylinder) and sign > 0:

        def wall_and_caps(p, m):
            h, rho = _axial_radial(p, geometry.center, geometry.unit_axis)
            return jnp.stack([rho - geometry.radius + m, jnp.abs(h) - geometry.height / 2 + m])

        return _WallProgram(wall_and_caps, ((0, 1),), 2, True)
    if isinstance(geometry, BallUnion):
        n = geometry.centers.shape[0]

        def balls(p, m):
            d = safe_norm(p[None, :] - geometry.centers) - geometry._radii()
            return sign * d + m

        if sign < 0:
            return _WallProgram(balls, (tuple(range(n)),), n, n == 1)
        if n <= _MAX_CLAUSES:
            return _WallProgram(balls, tuple((i,) for i in range(n)), n, n == 1)
    return single(geometry)


def _subsets(a: int) -> np.ndarray:
    """(2^a, a) every subset of a rows as a mask, smallest first."""
    rows = sorted(itertools.product((False, True), repeat=a), key=sum)
    return np.asarray(rows, bool).reshape(-1, a)


def _cross(u, v):
    return jnp.stack(
        [
            u[..., 1] * v[..., 2] - u[..., 2] * v[..., 1],
            u[..., 2] * v[..., 0] - u[..., 0] * v[..., 2],
            u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0],
        ],
        axis=-1,
    )


def _masked_solve(gram, r, s):
    """Solve G_S lam = r_S on the rows `s` of the (a, a) Gram matrix of unit normals, a <= 3
    (lam = 0 elsewhere), and whether those normals are linearly independent.

    The inverse in closed form (the adjugate: for a = 3 the cross products of G's columns
    over det G), elementwise operations that XLA fuses over atoms and subsets (a batched
    LAPACK solve or `pinv` of these tiny matrices ran 10-40x slower, measured on 20 atoms).
    det G_S is the squared volume spanned by the normals, so a dependent set shows as
    det <= 1000 eps; it is reported, not solved (`_nearest` never needs one).
    """
    a = gram.shape[-1]
    eye = np.eye(a, dtype=bool)
    g = jnp.where(s[:, None] & s[None, :], gram, jnp.where(eye, 1.0, 0.0))
    r = jnp.where(s, r, 0.0)
    if a == 1:
        det, inv = g[0, 0], jnp.ones((1, 1), g.dtype)
    elif a == 2:
        det = g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0]
        inv = jnp.stack([jnp.stack([g[1, 1], -g[0, 1]]), jnp.stack([-g[1, 0], g[0, 0]])])
    elif a == 3:
        inv = jnp.stack([_cross(g[1], g[2]), _cross(g[2], g[0]), _cross(g[0], g[1])])
        det = jnp.sum(g[0] * inv[0])
    else:  # pragma: no cover - a <= dim <= 3
        raise ValueError(f"at most 3 active pieces per atom, got {a}")
    independent = det > 1000 * eps(gram.dtype)
    lam = (inv @ r) / jnp.where(independent, det, 1.0)
    return jnp.where(s & independent, lam, 0.0), independent


def _nearest(w0, normals, b, rows, equal, tol, orthogonal: bool = False):
    """The point of {w : n_j . w <= b_j (j in rows), n_j . w = b_j (j in equal)} nearest to
    w0, for one atom: a QP with at most a few constraints in `dim` unknowns.

    Every subset S of the rows with independent normals is tried as the active set:
    w = w0 - N_S^T lam with N_S N_S^T lam = N_S w0 - b_S, the projection of w0 onto the
    affine set {N_S w = b_S}.  The answer is the candidate nearest to w0 among those feasible
    for all rows (within `tol`): the optimum w* is feasible and is the candidate of any
    maximal independent subset of its active set (KKT: w0 - w* lies in the span of the
    active normals), and every feasible candidate is no nearer.  That is the exact QP
    solution, with no sign test on multipliers and no iteration: 2^a small solves,
    a <= dim (the enumeration form of an active-set method, Nocedal & Wright, *Numerical
    Optimization*, 2nd ed., sec. 16.5).

    With one row, or rows whose normals are orthonormal (`orthogonal`, static: a box's faces),
    the QP separates: lam_j = max(n_j . w0 - b_j, 0) (n_j . w0 - b_j on equalities), the
    closed form every smooth wall and every box takes.

    Returns the point, its multipliers lam (a,) (zero off the chosen set) and whether some
    candidate was feasible (if none is, the least infeasible).
    """
    if orthogonal or normals.shape[0] == 1:
        excess = normals @ w0 - b
        lam = jnp.where(rows, jnp.where(equal, excess, jnp.maximum(excess, 0.0)), 0.0)
        return w0 - lam @ normals, lam, jnp.asarray(True)
    subsets = jnp.asarray(_subsets(normals.shape[0]))
    gram = normals @ normals.T
    residual = normals @ w0 - b

    def candidate(s):
        s = s & rows
        lam, independent = _masked_solve(gram, residual, s)
        w = w0 - lam @ normals
        slack = normals @ w - b
        # the rows in S hold by construction (to rounding, which grows as det G_S shrinks):
        # only the others are tested
        bad = jnp.max(jnp.where(rows & ~s, jnp.maximum(slack, 0.0), 0.0))
        bad = jnp.where(jnp.any(equal & rows & ~s) | ~independent, jnp.inf, bad)
        return w, lam, bad, jnp.sum((w - w0) ** 2)

    w, lam, bad, dist = jax.vmap(candidate)(subsets)
    ok = bad <= tol
    best = _pick(ok, dist, bad)
    return w[best], lam[best], jnp.any(ok)


def _pick(ok, dist, fallback):
    """Index of the smallest `dist` where `ok`, or of the smallest `fallback` if none is."""
    return jnp.where(jnp.any(ok), jnp.argmin(jnp.where(ok, dist, jnp.inf)), jnp.argmin(fallback))


class _Clauses(NamedTuple):
    """A wall's pieces at one point, arranged by clause: the `a` largest of each clause."""

    index: Int[Array, "c a"]  # piece indices (into the program's pieces)
    present: Bool[Array, "c a"]
    values: Float[Array, "c a"]
    normals: Float[Array, "c a d"]
    worst: Float[Array, " c"]  # max over the whole clause: <= 0 where the point is in it


class AbstractWall(AbstractAtomConstraint):
    """Inequality g(x_a) = s d(x_a) + margin <= 0 on selected atoms, d a geometry's SDF.

    s = +1 keeps atoms inside (d <= -margin), s = -1 outside (d >= margin).  The set is
    handled as a union of intersections of smooth pieces h_j <= 0 (`_wall_program`): a box's
    faces, a cylinder's wall and caps, the leaves of a CSG tree.  Near an edge or a
    corner several pieces are active at once, and every projection treats all of them
    together, per atom (a QP over the few largest pieces of each clause, `_nearest`):

    - positions: the Euclidean projection onto each clause by sequential projections onto
      its pieces' linearisations, p <- argmin |p' - y|^2 s.t. h_j(p) + n_j . (p' - p) <= 0
      (a fixed point is exactly a KKT point of the projection; one step is exact for planes,
      so a box is clipped to [lo + margin, hi - margin] in one step, and for curved pieces the
      steps contract by about distance / radius of curvature); the nearest clause wins;
    - forces: the projection onto the tangent cone {v : n_j . v <= 0, j active}, an atom on
      a piece within `ctx.active` (a few ulps), of the nearest clause containing the atom:
      the projected gradient whose norm is the KKT residual that fmax tests;
    - step directions: see `project_direction`.

    The old single-normal step x <- x - max(g, 0) n and cone projection were exact only on
    smooth parts: at a box's edge the SDF's gradient is the average of the two face normals,
    a force pulling the atom out along the edge's diagonal was never fully blocked, and FIRE
    and L-BFGS stalled at fmax ~ 2 (issue 17).
    """

    geometry: eqx.AbstractVar[AbstractGeometry]
    margin: eqx.AbstractVar[Float[Array, ""]]
    atoms: eqx.AbstractVar[Int[Array, " k"] | None]
    sign: ClassVar[float]

    def check(self, n_atoms, dim):
        name = type(self).__name__
        _check_range(self.atoms, n_atoms, f"{name} atoms")
        if self.geometry.dim != dim:
            raise ValueError(
                f"{name} geometry is {self.geometry.dim}D but the positions are {dim}D"
            )

    def _program(self) -> _WallProgram:
        return _wall_program(self.geometry, self.sign)  # static recursion, at trace time

    def _level(self, x):
        d = jax.vmap(self.geometry._sdf)(x)
        return self.sign * d + self.margin.astype(x.dtype)

    def _clauses(self, p: Float[Array, " d"]) -> _Clauses:
        """The pieces at one point, the `a` = min(width, dim) largest of each clause: more
        than dim smooth pieces meet at a point only in degenerate arrangements (the apex of
        a pyramid), where the projections see the dim most violated."""
        program = self._program()
        pieces, clauses = program.pieces, program.clauses
        margin = self.margin.astype(p.dtype)
        values = pieces(p, margin)
        normals = safe_normalize(jax.jacfwd(pieces)(p, margin))
        width = max(len(c) for c in clauses)
        a = min(width, p.shape[0], 3)
        if clauses == (tuple(range(width)),):  # one clause (the common case): no gathers
            present = jnp.ones((1, a), bool)
            worst = jnp.max(values)[None]
            if a == width:
                index = jnp.arange(a, dtype=jnp.int32)[None, :]
                return _Clauses(index, present, values[None, :], normals[None], worst)
            _, index = jax.lax.top_k(values, a)
            return _Clauses(index[None], present, values[index][None], normals[index][None], worst)
        index = np.zeros((len(clauses), width), np.int32)
        present = np.zeros((len(clauses), width), bool)
        for i, c in enumerate(clauses):  # static: the clauses of the program
            index[i, : len(c)] = c
            present[i, : len(c)] = True
        index, present = jnp.asarray(index), jnp.asarray(present)
        key = jnp.where(present, values[index], -jnp.inf)
        worst = jnp.max(key, axis=1)
        if a < width:
            _, pos = jax.lax.top_k(key, a)
            index = jnp.take_along_axis(index, pos, axis=1)
            present = jnp.take_along_axis(present, pos, axis=1)
        return _Clauses(index, present, values[index], normals[index], worst)

    def _movable(self, x, ctx):
        return _mask(self.atoms, x.shape[0]) & ctx.free

    def _sqp_step(self, p, y, k, tol):
        """One step of the projection of y onto clause k from the iterate p: the QP over the
        clause's pieces linearised at p, n_j . p' <= n_j . p - h_j (see the class doc)."""
        cl = self._clauses(p)
        normals, values, present = cl.normals[k], cl.values[k], cl.present[k]
        b = normals @ p - values
        orthogonal = self._program().orthogonal
        return _nearest(y, normals, b, present, jnp.zeros_like(present), tol, orthogonal)[0]

    def project_positions(self, x, ctx):
        n_clauses = len(self._program().clauses)
        dtype = x.dtype
        scale = jnp.maximum(jnp.max(jnp.abs(x)), 1.0)
        stop = tol = 16 * eps(dtype) * scale  # a fixed point, feasible, to a few ulps
        violated = self._movable(x, ctx) & (self._pieces_violation(x) > 0)
        clauses = jnp.arange(n_clauses)
        # every atom's iterate for every clause, all atoms in one loop (which runs no step
        # when nothing is violated, the common case once the atoms sit on the walls)
        step = jax.vmap(
            jax.vmap(lambda p, y, k: self._sqp_step(p, y, k, tol), in_axes=(0, None, 0)),
            in_axes=(0, 0, None),
        )

        def cond(carry):
            _, it, moved = carry
            return (it < _WALL_STEPS) & (moved > stop)

        def body(carry):
            p, it, _ = carry
            new = jnp.where(violated[:, None, None], step(p, x, clauses), p)
            return new, it + 1, jnp.max(safe_norm(new - p))

        p0 = jnp.broadcast_to(x[:, None, :], (x.shape[0], n_clauses, x.shape[1]))
        moved0 = jnp.where(jnp.any(violated), jnp.inf, 0.0).astype(dtype)
        p, _, _ = jax.lax.while_loop(cond, body, (p0, jnp.int32(0), moved0))
        if n_clauses == 1:
            return p[:, 0]
        # the nearest clause that holds its projection
        worst = jax.vmap(jax.vmap(lambda q, k: self._clauses(q).worst[k], in_axes=(0, 0)))(
            p, jnp.broadcast_to(clauses, p.shape[:2])
        )
        dist = jnp.sum((p - x[:, None, :]) ** 2, axis=2)
        best = jax.vmap(lambda w, d: _pick(w <= ctx.active, d, w))(worst, dist)
        return jnp.take_along_axis(p, best[:, None, None], axis=1)[:, 0]

    def _pieces_violation(self, x):
        """(n,) how far each atom is outside the set by its pieces (<= 0: inside)."""
        return jax.vmap(lambda p: jnp.min(self._clauses(p).worst))(x)

    def _cone(self, p, f, band):
        """The tangent-cone projection of the force f at one point p: (projected force, the
        chosen clause's pieces, multipliers and active mask)."""
        cl = self._clauses(p)
        active = cl.present & (cl.values >= -band)
        tol = 64 * eps(f.dtype) * jnp.maximum(safe_norm(f), jnp.finfo(f.dtype).tiny)
        if cl.worst.shape[0] == 1:
            zeros = jnp.zeros(active.shape[1], f.dtype)
            none = jnp.zeros_like(active[0])
            orthogonal = self._program().orthogonal
            w, lam, _ = _nearest(f, cl.normals[0], zeros, active[0], none, tol, orthogonal)
            return w, cl.normals[0], lam, active[0], cl.index[0], jnp.int32(0), tol
        w, lam, _ = jax.vmap(
            lambda n, act: _nearest(
                f, n, jnp.zeros(n.shape[0], f.dtype), act, jnp.zeros_like(act), tol
            )
        )(cl.normals, active)
        # the union's tangent cone is the union of the cones of the clauses that contain p:
        # its projection is the nearest of theirs
        dist = jnp.sum((w - f[None, :]) ** 2, axis=1)
        best = _pick(cl.worst <= band, dist, cl.worst)
        return w[best], cl.normals[best], lam[best], active[best], cl.index[best], best, tol

    def project_forces(self, x, f, ctx):
        sel = _mask(self.atoms, x.shape[0])
        w = jax.vmap(lambda p, g: self._cone(p, g, ctx.active)[0])(x, f)
        return jnp.where(sel[:, None], w, f)

    def _binding(self, p, f, band):
        """At one point with the (unprojected) force f: the chosen clause's pieces, which of
        them are active, which bind (a positive multiplier of the force projection), and a
        signature of the binding set."""
        _, normals, lam, active, index, clause, tol = self._cone(p, f, band)
        binding = active & (lam > tol)
        code = jnp.where(binding, index.astype(jnp.uint32) + jnp.uint32(1), jnp.uint32(0))
        code = jnp.sum(code * jnp.uint32(2654435761), dtype=jnp.uint32)
        return normals, active, binding, code + clause.astype(jnp.uint32)

    def _direction(self, p, v, f, band):
        """One atom's admissible step direction (see `project_direction`)."""
        normals, active, binding, _ = self._binding(p, f, band)
        tol = 64 * eps(v.dtype) * jnp.maximum(safe_norm(v), jnp.finfo(v.dtype).tiny)
        orthogonal = self._program().orthogonal
        zeros = jnp.zeros(normals.shape[0], v.dtype)
        w = _nearest(v, normals, zeros, active, binding, tol, orthogonal)[0]
        # a component into the binding pieces, which the position projection takes back.  On
        # a flat face it changes nothing; on a curved one a step in the tangent plane alone
        # leaves the surface by |step|^2 / (2 radius) on the feasible side (outside a ball):
        # the atom no longer counts as on the wall, its full force comes back, and L-BFGS
        # cycled on and off a sphere that many atoms pressed on (fmax 5-7, issue 17).  With
        # it every step ends beyond the binding pieces (first order against second) and is
        # projected back onto them, as the pressing force itself would be in the gradient
        # projection method (Bertsekas, SIAM J. Control Optim. 20, 221 (1982)).  The
        # direction u has n_j . u = 1 on every binding piece (N^T (N N^T)^-1 1), normalised (the
        # sum of their normals if they are dependent).
        ones = binding.astype(v.dtype)
        if orthogonal or normals.shape[0] == 1:
            into = safe_normalize(ones @ normals)
        else:
            mu, independent = _masked_solve(normals @ normals.T, ones, binding)
            into = safe_normalize(jnp.where(independent, mu, ones) @ normals)
        return w + jnp.where(jnp.any(binding), _PUSH * safe_norm(w), 0.0) * into

    def project_direction(self, x, v, f, ctx):
        # an atom the forces press onto pieces of the wall (positive multipliers of the force
        # projection) keeps no component along their normals, inward or outward: the face of
        # the active set, as in projected quasi-Newton methods (Bertsekas, SIAM J. Control
        # Optim. 20, 221 (1982)); other active pieces only lose outward components.  The cone
        # projection of `project_forces` would let a quasi-Newton direction, which is not the
        # force, step such an atom inward by a little every step while the force still
        # presses it outward: it would leave the active band, its unblocked force would set
        # fmax, and the next step would press it back (seen: LJ13 in a sphere of radius 1).
        sel = _mask(self.atoms, x.shape[0])
        w = jax.vmap(lambda p, d, g: self._direction(p, d, g, ctx.active))(x, v, f)
        return jnp.where(sel[:, None], w, v)

    def active_signature(self, x, f, ctx):
        sel = _mask(self.atoms, x.shape[0])
        code = jax.vmap(lambda p, g: self._binding(p, g, ctx.active)[3])(x, f)
        return jnp.where(sel, code, jnp.uint32(0))

    def violation(self, x, ctx):
        g = self._level(x)
        return jnp.max(jnp.where(_mask(self.atoms, x.shape[0]), jnp.maximum(g, 0.0), 0.0))


class KeepInside(AbstractWall):
    """Atoms (all, or `atoms`) stay inside `geometry`, at least `margin` from its boundary:
    d(x_a) <= -margin, d the geometry's signed distance (negative inside).

    E.g. `KeepInside(create_computational_domain_with_molecular_exclusion(...))` keeps atoms
    in the box and out of every exclusion ball.
    """

    geometry: AbstractGeometry
    margin: Float[Array, ""] = eqx.field(
        default=0.0, converter=_nonnegative_scalar("KeepInside margin")
    )
    atoms: Int[Array, " k"] | None = eqx.field(
        default=None, converter=_optional_indices("KeepInside atoms")
    )
    sign: ClassVar[float] = 1.0

    def __check_init__(self):
        if not isinstance(self.geometry, AbstractGeometry):
            raise ValueError(
                f"KeepInside geometry must be an opifex geometry, got "
                f"{type(self.geometry).__name__}"
            )


class KeepOutside(AbstractWall):
    """Atoms (all, or `atoms`) stay outside `geometry`, at least `margin` from it:
    d(x_a) >= margin.

    The outside of a box (or cylinder) is one piece, its SDF: with a margin its level set is
    a rounded box, smooth, and the projections are exact; with margin 0 its edges and
    corners are reflex (the allowed directions there are a union of half-spaces, not their
    intersection), and the one normal of the SDF allows only some of them.  Inside a CSG
    tree this applies to the leaves seen from outside (the ball of `Box - Sphere`).
    """

    geometry: AbstractGeometry
    margin: Float[Array, ""] = eqx.field(
        default=0.0, converter=_nonnegative_scalar("KeepOutside margin")
    )
    atoms: Int[Array, " k"] | None = eqx.field(
        default=None, converter=_optional_indices("KeepOutside atoms")
    )
    sign: ClassVar[float] = -1.0

    def __check_init__(self):
        if not isinstance(self.geometry, AbstractGeometry):
            raise ValueError(
                f"KeepOutside geometry must be an opifex geometry, got "
                f"{type(self.geometry).__name__}"
            )


def _positive_scalar(x) -> Array:
    arr = as_float_array(x)
    if arr.shape != ():
        raise ValueError(f"MinimumDistance distance must be a scalar, got shape {arr.shape}")
    if not isinstance(arr, jax.core.Tracer) and not bool(arr > 0):
        raise ValueError(f"MinimumDistance distance must be positive, got {float(arr)}")
    return arr


class MinimumDistance(AbstractAtomConstraint):
    """Every pair of atoms (all, or among `atoms`) at least `distance` apart.

    Dense over the selected pairs (minimum image in a cell).  Positions: each violating pair
    is pushed apart along its axis by its gap, shared between the free atoms, each atom's
    total push divided by its number of violating pairs (a damped Jacobi sweep, repeated
    while violated).  Forces: the exact projection onto the cone of forces that close no
    contact pair (gap >= -active), by projected steps on its dual (see `project_forces`).
    """

    distance: Float[Array, ""] = eqx.field(converter=_positive_scalar)
    atoms: Int[Array, " k"] | None = eqx.field(
        default=None, converter=_optional_indices("MinimumDistance atoms")
    )

    def check(self, n_atoms, dim):
        _check_range(self.atoms, n_atoms, "MinimumDistance atoms")

    def _pairs(self, x, ctx):
        """(n, n, d) axes u_ab (a -> b), distances, share of the correction moving a, and
        the mask of distinct selected pairs."""
        n = x.shape[0]
        r = _minimum_image(x[None, :, :] - x[:, None, :], ctx.cell)
        d = safe_norm(r)
        idx = jnp.arange(n)
        # coincident atoms: an antisymmetric fallback axis so the pair is still separated
        e0 = jnp.zeros(x.shape[1], x.dtype).at[0].set(1.0)
        sign = jnp.where(idx[None, :] > idx[:, None], 1.0, -1.0).astype(x.dtype)
        u = jnp.where((d > 0)[..., None], safe_normalize(r), sign[..., None] * e0[None, None, :])
        sel = _mask(self.atoms, n)
        pair = sel[:, None] & sel[None, :] & (idx[:, None] != idx[None, :])
        w = ctx.free.astype(x.dtype)
        total = w[:, None] + w[None, :]
        share = jnp.where(total > 0, w[:, None] / jnp.where(total > 0, total, 1.0), 0.0)
        return u, d, share, pair

    def project_positions(self, x, ctx):
        dmin = self.distance.astype(x.dtype)

        def sweep(x):
            u, d, share, pair = self._pairs(x, ctx)
            gap = jnp.where(pair, jnp.maximum(dmin - d, 0.0), 0.0)
            count = jnp.maximum(jnp.sum(gap > 0, axis=1), 1).astype(x.dtype)
            push = jnp.sum((share * gap)[..., None] * u, axis=1)
            return x - push / count[:, None], jnp.max(gap)

        def cond(carry):
            _, worst, it = carry
            return (it < _PAIR_STEPS) & (worst > 0)

        def body(carry):
            x, _, it = carry
            x, _ = sweep(x)
            return x, self._worst(x, ctx), it + 1

        return jax.lax.while_loop(cond, body, (x, self._worst(x, ctx), jnp.int32(0)))[0]

    def _worst(self, x, ctx):
        _, d, share, pair = self._pairs(x, ctx)
        movable = share + share.T > 0
        gap = jnp.where(pair & movable, self.distance.astype(x.dtype) - d, 0.0)
        return jnp.max(jnp.maximum(gap, 0.0))

    def project_forces(self, x, f, ctx):
        # The Euclidean projection of f (free atoms only) onto the cone of forces that close
        # no contact pair: (f'_b - f'_a) . u_ab >= 0 wherever |x_b - x_a| <= d_min.  By KKT,
        # f'_a = f_a - sum_b lam_ab share_ab u_ab with multipliers lam >= 0 (symmetric), each
        # pair's closing rate >= 0 and zero where lam > 0.  The multipliers come from
        # projected gradient steps on the dual, lam <- max(0, lam - w closing(lam))
        # (Bertsekas, Nonlinear Programming, 3rd ed., sec. 2.3 and 6.1); w = 1 / (largest
        # number of contacts of an atom) bounds the dual Hessian's largest eigenvalue
        # (Gershgorin), so the steps converge.  Isolated contacts take one step; pairs that
        # share atoms need more (a plain sweep of corrections, without multipliers that can
        # shrink again, over-corrects them: 0.09 off the projection for four atoms in a
        # rhombus).
        u, d, share, pair = self._pairs(x, ctx)
        contact = pair & (d <= self.distance.astype(x.dtype) + ctx.active)
        dtype = f.dtype
        degree = jnp.max(jnp.sum(contact, axis=1))
        w = 1.0 / jnp.maximum(degree, 1).astype(dtype)
        scale = jnp.maximum(jnp.max(jnp.abs(f)), jnp.finfo(dtype).tiny)

        def forces(lam):
            return f - jnp.sum((share * lam)[..., None] * u, axis=1)

        def closing(lam):
            g = forces(lam)
            return vdot(g[None, :, :] - g[:, None, :], u)  # (f'_b - f'_a) . u_ab, symmetric

        def kkt(lam, c):
            # infeasibility and complementarity, in force units
            slack = jnp.maximum(-c, 0.0) + jnp.where(lam > 0, jnp.abs(c), 0.0)
            return jnp.max(jnp.where(contact, slack, 0.0))

        def cond(carry):
            lam, c, it = carry
            return (it < _PAIR_FORCE_STEPS) & (kkt(lam, c) > 64 * eps(dtype) * scale)

        def body(carry):
            lam, c, it = carry
            lam = jnp.where(contact, jnp.maximum(lam - w * c, 0.0), 0.0)
            return lam, closing(lam), it + 1

        lam0 = jnp.zeros(contact.shape, dtype)
        lam, _, _ = jax.lax.while_loop(cond, body, (lam0, closing(lam0), jnp.int32(0)))
        return forces(lam)

    def violation(self, x, ctx):
        _, d, _, pair = self._pairs(x, ctx)
        gap = jnp.where(pair, self.distance.astype(x.dtype) - d, 0.0)
        return jnp.max(jnp.maximum(gap, 0.0))


# ---------------------------------------------------------------- the list of constraints


def as_atom_constraints(constraints) -> tuple[AbstractAtomConstraint, ...]:
    """A tuple of atom constraints from one constraint or a sequence; ValueError otherwise."""
    if isinstance(constraints, AbstractAtomConstraint):
        constraints = (constraints,)
    try:
        out = tuple(constraints)
    except TypeError:
        raise ValueError(
            f"constraints must be an atom constraint or a sequence of them, got "
            f"{type(constraints).__name__}"
        ) from None
    for c in out:
        if not isinstance(c, AbstractAtomConstraint):
            raise ValueError(
                "constraints must be FixAtoms, FixCenterOfMass, FixBondLengths, KeepInside, "
                f"KeepOutside or MinimumDistance objects, got {type(c).__name__}"
            )
    return out


def free_mask(constraints, n: int) -> Bool[Array, " n"]:
    """(n,) False for atoms frozen by any `FixAtoms`."""
    frozen = jnp.zeros(n, bool)
    for c in constraints:  # a loop over the few constraint objects, not over atoms
        if isinstance(c, FixAtoms):
            frozen = frozen | c.fixed_mask(n)
    return ~frozen


def project_positions(constraints, x, ctx, sweeps: int):
    """Apply every constraint's position projection in turn, repeated while any is violated
    (at most `sweeps` rounds: alternating projections, von Neumann / Bregman style), then
    `FixAtoms` last so fixed atoms are restored exactly."""
    others = [c for c in constraints if not isinstance(c, FixAtoms)]
    fixed = [c for c in constraints if isinstance(c, FixAtoms)]

    def one_round(x):
        for c in others:
            x = c.project_positions(x, ctx)
        return x

    if len(others) > 1:

        def cond(carry):
            x, it = carry
            return (it < sweeps) & (jnp.max(violations(others, x, ctx)) > 0.01 * ctx.tol)

        x = jax.lax.while_loop(cond, lambda c: (one_round(c[0]), c[1] + 1), (x, jnp.int32(0)))[0]
    else:
        x = one_round(x)
    for c in fixed:
        x = c.project_positions(x, ctx)
    return x


def _project_vector(constraints, x, v, ctx, sweeps: int, step):
    """`step(c, v)` for every constraint but `FixAtoms` (`sweeps` rounds when several
    interact), with `FixAtoms`' force projection before and after."""
    others = [c for c in constraints if not isinstance(c, FixAtoms)]
    fixed = [c for c in constraints if isinstance(c, FixAtoms)]
    rounds = sweeps if len(others) > 1 else 1
    for c in fixed:
        v = c.project_forces(x, v, ctx)

    def one_round(_, v):
        for c in others:
            v = step(c, v)
        return v

    if others:
        v = jax.lax.fori_loop(0, rounds, one_round, v) if rounds > 1 else one_round(0, v)
    for c in fixed:
        v = c.project_forces(x, v, ctx)
    return v


def project_forces(constraints, x, f, ctx, sweeps: int):
    """Apply every constraint's force projection in turn (`sweeps` rounds when several
    constraints interact), `FixAtoms` first and last."""
    return _project_vector(constraints, x, f, ctx, sweeps, lambda c, v: c.project_forces(x, v, ctx))


def project_directions(constraints, x, v, f, ctx, sweeps: int):
    """`project_forces` for a step direction v: each constraint's `project_direction` with
    the unprojected forces f (the same order and rounds).

    v = None asks for `active_signature(constraints, x, f, ctx)` instead: that is how a
    solver holding only the driver's `tangent(v)` closure learns the active set."""
    if v is None:
        return active_signature(constraints, x, f, ctx)
    return _project_vector(
        constraints, x, v, ctx, sweeps, lambda c, w: c.project_direction(x, w, f, ctx)
    )


def active_signature(constraints, x, f, ctx) -> Array:
    """(n,) uint32 per atom: a code of every constraint's binding set at `x` under the
    unprojected forces f (walls: the pieces an atom is pressed onto), equal where and only
    where (up to hash collisions) the binding sets are equal."""
    code = jnp.zeros(x.shape[0], jnp.uint32)
    for k, c in enumerate(constraints):  # the few constraint objects
        code = code * jnp.uint32(1000003) + c.active_signature(x, f, ctx) * jnp.uint32(2 * k + 1)
    return code


def violations(constraints, x, ctx) -> Float[Array, " k"]:
    """(k,) every constraint's violation at `x`."""
    if not constraints:
        return jnp.zeros((0,), x.dtype)
    return jnp.stack([c.violation(x, ctx) for c in constraints])
