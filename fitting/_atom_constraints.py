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
| `KeepInside(geometry, margin)` | d(x_a) <= -margin | x <- x - max(d + margin, 0) n |
| `KeepOutside(geometry, margin)` | d(x_a) >= margin | x <- x + max(margin - d, 0) n |
| `MinimumDistance(distance)` | abs(x_a - x_b) >= d_min | push violating pairs apart |
"""

from __future__ import annotations

import abc
from typing import ClassVar, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from opifex.geometry import AbstractGeometry
from opifex.geometry._numerics import as_float_array, eps, safe_norm, safe_normalize, vdot
from opifex.geometry.molecular import PeriodicCell

from .energies._base import check_indices

# iteration budgets of the nonlinear projections (each stops early once converged)
_BOND_NEWTON_STEPS = 20
_WALL_STEPS = 8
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


class AbstractWall(AbstractAtomConstraint):
    """Inequality g(x_a) = s d(x_a) + margin <= 0 on selected atoms, d a geometry's SDF.

    s = +1 keeps atoms inside (d <= -margin), s = -1 outside (d >= margin).  The projection
    x <- x - max(g, 0) s n(x) (n the SDF's normalised gradient) lands on the level set in one
    step where the SDF is exact (its gradient has unit norm and points to the nearest
    boundary point); for CSG bounds it is repeated (up to 8 times) while violated.  Forces
    lose their component along s n only for atoms on the bound (g >= -tol) that are pushed
    outward (f . s n > 0): the projection onto the cone of admissible directions (on the
    bound: within `ctx.active`, a few ulps).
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

    def _level(self, x):
        d, grad = jax.vmap(jax.value_and_grad(self.geometry._sdf))(x)
        n = safe_normalize(grad)
        margin = self.margin.astype(x.dtype)
        return self.sign * d + margin, self.sign * n

    def _movable(self, x, ctx):
        return _mask(self.atoms, x.shape[0]) & ctx.free

    def project_positions(self, x, ctx):
        movable = self._movable(x, ctx)

        def excess(x):
            g, n = self._level(x)
            return jnp.where(movable, jnp.maximum(g, 0.0), 0.0), n

        def cond(carry):
            x, it = carry
            return (it < _WALL_STEPS) & (jnp.max(excess(x)[0]) > 0)

        def body(carry):
            x, it = carry
            e, n = excess(x)
            return x - e[:, None] * n, it + 1

        return jax.lax.while_loop(cond, body, (x, jnp.int32(0)))[0]

    def project_forces(self, x, f, ctx):
        g, n = self._level(x)
        outward = vdot(f, n)
        blocked = _mask(self.atoms, x.shape[0]) & (g >= -ctx.active) & (outward > 0)
        return f - jnp.where(blocked, outward, 0.0)[:, None] * n

    def project_direction(self, x, v, f, ctx):
        # an atom the forces press onto the bound (a positive multiplier) keeps no normal
        # component at all, inward or outward: the face of the active set, as in projected
        # quasi-Newton methods (Bertsekas, SIAM J. Control Optim. 20, 221 (1982)).  The cone
        # projection of `project_forces` would let a quasi-Newton direction, which is not the
        # force, step such an atom inward by a little every step while the force still
        # presses it outward: it would leave the active band, its unblocked force would set
        # fmax, and the next step would press it back (seen: LJ13 in a sphere of radius 1).
        g, n = self._level(x)
        on = _mask(self.atoms, x.shape[0]) & (g >= -ctx.active)
        along = vdot(v, n)
        drop = on & ((vdot(f, n) > 0) | (along > 0))
        return v - jnp.where(drop, along, 0.0)[:, None] * n

    def violation(self, x, ctx):
        g, _ = self._level(x)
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
    d(x_a) >= margin."""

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
    the unprojected forces f (the same order and rounds)."""
    return _project_vector(
        constraints, x, v, ctx, sweeps, lambda c, w: c.project_direction(x, w, f, ctx)
    )


def violations(constraints, x, ctx) -> Float[Array, " k"]:
    """(k,) every constraint's violation at `x`."""
    if not constraints:
        return jnp.zeros((0,), x.dtype)
    return jnp.stack([c.violation(x, ctx) for c in constraints])
