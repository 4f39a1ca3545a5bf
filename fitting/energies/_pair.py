"""Pair potentials: Lennard-Jones, Morse and shifted-force Coulomb.

All pair terms share one summation (`AbstractPairEnergy.__call__`, jitted as a whole), with
three paths:

- `graph` given (and a finite cutoff): the edges of a `RadiusGraph`.  Displacements are
  recomputed from the positions, the cell and the graph's integer shifts, so a graph built
  with a skin stays valid (and differentiable) while atoms move less than half the skin.
  The shifts refer to the positions as given to `radius_graph`: wrapping atoms back into the
  cell changes them, so rebuild the graph after wrapping.
  Edges at or beyond the term's own cutoff are masked (the graph may be built with a larger
  radius), and each unordered pair, present as two directed edges, is counted once.
- no graph, no cell: all pairs, O(n^2), for clusters (evaluated as the (n, n) block of
  ordered pairs with weight 1/2, which differentiates without scatters).
- no graph, a cell: all pairs under the minimum image convention, which is exact only
  when the cutoff is below half of every perpendicular width of the cell (then at most one
  image of each pair, the rounded one, lies within the cutoff).  This is checked: a
  `ValueError` for a concrete cell, an `eqx.error_if` run-time error for a traced one.
  Larger cutoffs need a graph, which sums every image.

A pair term without cutoff has infinite range; with a cell that is a `ValueError`, and
without one it ignores any graph and sums all pairs exactly.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from opifex.geometry._numerics import safe_norm, safe_sqrt
from opifex.geometry._validation import check_shape, finite, is_traced, positive

from ._base import AbstractEnergy, check_call, check_cutoff, nan_unless_finite

# e^2 / (4 pi epsilon_0) in eV * Angstrom / e^2, from the CODATA 2018 constants
COULOMB_CONSTANT_EV_ANGSTROM = 14.399645


def _check_minimum_image(cell, cutoff: float, name: str) -> None:
    widths = cell.image_widths  # +inf along open axes
    if is_traced(widths):
        return  # checked at run time by `_guard_minimum_image`
    widths = np.asarray(widths)
    if np.any(2 * cutoff >= widths):
        raise ValueError(
            f"{name}: without a graph the minimum image convention is used, which needs the "
            f"cutoff {cutoff} below half of every periodic width of the reduced cell "
            f"{widths.round(6).tolist()}; pass graph=radius_graph(positions, cutoff, cell=cell)"
        )


def _guard_minimum_image(total, cell, cutoff: float, name: str):
    # inside the jitted sum the lattice is always traced: this is the run-time twin of
    # `_check_minimum_image` (which already raised for a concrete cell)
    return eqx.error_if(
        total,
        jnp.any(2 * cutoff >= cell.image_widths),
        f"{name}: the cutoff is not below half of every periodic width of the (traced) "
        "cell, so the minimum image convention is not exact; pass a radius graph",
    )


class AbstractPairEnergy(AbstractEnergy):
    """A sum over atom pairs of a pair energy u_ij(r) that vanishes at r >= cutoff.

    Subclasses give `pair_energy` (for 0 < r, any cutoff shift included),
    `coincident_energy` (its limit at r -> 0, where the formula itself is not evaluated) and
    `check_atoms` (static checks of per-atom parameters against the number of atoms).
    """

    @abc.abstractmethod
    def pair_energy(
        self, r: Float[Array, ""], i: Int[Array, ""], j: Int[Array, ""]
    ) -> Float[Array, ""]:
        """Energy of atoms i and j at distance 0 < r < cutoff (shift included)."""

    @abc.abstractmethod
    def coincident_energy(self, i: Int[Array, ""], j: Int[Array, ""]) -> Float[Array, ""]:
        """The limit r -> 0+ of `pair_energy` (may be +-inf)."""

    @abc.abstractmethod
    def check_atoms(self, n_atoms: int) -> None:
        """Raise ValueError when per-atom parameters do not fit `n_atoms` atoms."""

    def __call__(self, positions, cell=None, graph=None):
        positions = check_call(positions, cell, graph)
        self.check_atoms(positions.shape[0])
        name, cutoff = type(self).__name__, self.cutoff
        if cell is not None and cutoff is None:
            raise ValueError(
                f"{name} with cutoff=None has infinite range: a periodic cell needs a finite cutoff"
            )
        if cutoff is None:
            graph = None  # infinite range: every pair, whatever graph the caller built
        if cell is not None and graph is None:
            _check_minimum_image(cell, cutoff, name)
        return nan_unless_finite(_pair_sum(self, positions, cell, graph), positions, cell)

    def _edge_energy(self, r, i, j, active):
        live = active & (r > 0)
        # Double where: padding edges (r = 0) and coincident atoms evaluate the formula at a
        # harmless distance, so no inf/NaN derivative is multiplied by a zero cotangent.
        harmless = 1.0 if self.cutoff is None else self.cutoff
        safe_r = jnp.where(live, r, harmless)
        energy = self.pair_energy(safe_r, i, j)
        return jnp.where(live, energy, jnp.where(active, self.coincident_energy(i, j), 0.0))


def _signed_infinity(x: Array) -> Array:
    # +-inf by the sign of x, 0 at 0, with zero derivative (a product with inf would make
    # the parameter gradients NaN through its zero cotangent)
    return jnp.where(x > 0, jnp.inf, jnp.where(x < 0, -jnp.inf, 0.0))


class LennardJones(AbstractPairEnergy):
    """Lennard-Jones 12-6 pairs, truncated and shifted at the cutoff.

    u(r) = 4 epsilon ((sigma / r)^12 - (sigma / r)^6) (Lennard-Jones, Proc. R. Soc. Lond. A
    106, 463 (1924)), minimum -epsilon at r = 2^(1/6) sigma; with a cutoff r_c the pair
    energy is u(r) - u(r_c) for r < r_c and 0 beyond, so the energy is continuous (the force
    jumps by -u'(r_c)): the truncated-and-shifted potential of Allen & Tildesley, Computer
    Simulation of Liquids (Oxford, 2nd ed. 2017).  ASE's `LennardJones(rc=..., smooth=False)`
    uses the same shift.

    Args:
        epsilon: well depth (scalar, any energy unit).
        sigma: length scale, > 0 (scalar).
        cutoff: static interaction range r_c, or None for the untruncated potential (open
            systems only).
    """

    epsilon: Float[Array, ""] = eqx.field(default=1.0, converter=finite("epsilon"))
    sigma: Float[Array, ""] = eqx.field(default=1.0, converter=positive("sigma"))
    cutoff: float | None = eqx.field(default=None, static=True, converter=check_cutoff)

    def __check_init__(self):
        check_shape(self.epsilon, (), "epsilon")
        check_shape(self.sigma, (), "sigma")

    def _unshifted(self, r):
        sr6 = (self.sigma / r) ** 6
        return 4 * self.epsilon * (sr6 * sr6 - sr6)

    def pair_energy(self, r, i, j):
        if self.cutoff is None:
            return self._unshifted(r)
        return self._unshifted(r) - self._unshifted(jnp.asarray(self.cutoff, r.dtype))

    def coincident_energy(self, i, j):
        return _signed_infinity(self.epsilon)

    def check_atoms(self, n_atoms):
        return None


class Morse(AbstractPairEnergy):
    """Morse pairs, shifted at the cutoff.

    u(r) = D_e (1 - exp(-a (r - r_e)))^2 - D_e (Morse, Phys. Rev. 34, 57 (1929), with the
    energy zero at infinite separation): -D_e at r = r_e, finite at r = 0.  With a cutoff the
    pair energy is u(r) - u(r_c) for r < r_c and 0 beyond (continuous energy).

    Args:
        D_e: well depth (scalar).
        a: inverse width, > 0 (scalar, 1 / length).
        r_e: equilibrium distance (scalar).
        cutoff: static interaction range, or None (open systems only).
    """

    D_e: Float[Array, ""] = eqx.field(converter=finite("D_e"))
    a: Float[Array, ""] = eqx.field(converter=positive("a"))
    r_e: Float[Array, ""] = eqx.field(converter=positive("r_e"))
    cutoff: float | None = eqx.field(default=None, static=True, converter=check_cutoff)

    def __check_init__(self):
        check_shape(self.D_e, (), "D_e")
        check_shape(self.a, (), "a")
        check_shape(self.r_e, (), "r_e")

    def _unshifted(self, r):
        # 1 - exp(-x) as -expm1(-x): no cancellation near the minimum
        x = -jnp.expm1(-self.a * (r - self.r_e))
        return self.D_e * x * x - self.D_e

    def pair_energy(self, r, i, j):
        if self.cutoff is None:
            return self._unshifted(r)
        return self._unshifted(r) - self._unshifted(jnp.asarray(self.cutoff, r.dtype))

    def coincident_energy(self, i, j):
        return self.pair_energy(jnp.zeros((), self.r_e.dtype), i, j)

    def check_atoms(self, n_atoms):
        return None


class Coulomb(AbstractPairEnergy):
    """Coulomb pairs in the undamped shifted-force form (energy and force vanish at r_c).

    u(r) = k q_i q_j (1/r - 1/r_c + (r - r_c) / r_c^2) for r < r_c, 0 beyond: the shifted-
    force truncation of Levitt, Hirshberg, Sharon & Daggett, Comput. Phys. Commun. 91, 215
    (1995), the alpha = 0 case of the damped shifted force of Fennell & Gezelter, J. Chem.
    Phys. 124, 234104 (2006).  It is a pairwise approximation to the Ewald sum that is good
    for neutral, screened systems with r_c of 10-15 Angstrom; it is not an Ewald sum.  With
    `cutoff=None` (open systems only) it is the bare k q_i q_j / r.

    Units: the default `coulomb_constant` k = e^2 / (4 pi epsilon_0) = 14.399645 eV Angstrom,
    so charges are in elementary charges, distances in Angstrom and energies in eV; pass
    332.0637 for kcal/mol with Angstrom, or 1.0 for Hartree atomic units.

    Args:
        charges: (n,) charge of every atom.
        cutoff: static interaction range r_c, or None (bare Coulomb, open systems only).
        coulomb_constant: k, > 0 (scalar).
    """

    charges: Float[Array, " n"] = eqx.field(converter=finite("charges"))
    cutoff: float | None = eqx.field(static=True, converter=check_cutoff)
    coulomb_constant: Float[Array, ""] = eqx.field(
        default=COULOMB_CONSTANT_EV_ANGSTROM, converter=positive("coulomb_constant")
    )

    def __check_init__(self):
        check_shape(self.charges, (None,), "charges")
        check_shape(self.coulomb_constant, (), "coulomb_constant")

    def pair_energy(self, r, i, j):
        kqq = self.coulomb_constant * self.charges[i] * self.charges[j]
        if self.cutoff is None:
            return kqq / r
        rc = jnp.asarray(self.cutoff, r.dtype)
        return kqq * (1 / r - 1 / rc + (r - rc) / (rc * rc))

    def coincident_energy(self, i, j):
        return _signed_infinity(self.charges[i] * self.charges[j])

    def check_atoms(self, n_atoms):
        if self.charges.shape[0] != n_atoms:
            raise ValueError(
                f"charges must have shape ({n_atoms},), one per atom, got shape "
                f"{tuple(self.charges.shape)}"
            )


@eqx.filter_jit
def _pair_sum(term: AbstractPairEnergy, positions, cell, graph):
    """The pair sum of `term` (arguments already checked).

    Jitted as a whole: called eagerly, the vmapped edge kernel and its gradient would
    otherwise dispatch (and compile) dozens of small operations one by one; inside an outer
    jit this simply inlines.
    """
    cutoff = term.cutoff
    if graph is not None:
        i, j = graph.senders, graph.receivers
        disp = positions[j] - positions[i]
        if cell is not None:
            disp = disp + graph.shifts.astype(positions.dtype) @ cell.lattice_vectors
        active = graph.mask
        weight = 0.5  # both directions of every pair are edges
        r = safe_norm(disp)
    else:
        # Every ordered pair (i, j), i != j, weighted 1/2, as one (n, n) block laid out
        # coordinate-major, (3, n n): the gradient is then sums over rows and columns and
        # every elementwise pass runs over long contiguous rows.  The n (n - 1) / 2 pairs
        # i < j would gather positions and scatter-add the gradient back, which XLA on CPU
        # does element by element, and an (n n, 3) layout reduces over axes of length 3:
        # measured for LJ38 value and gradient, this is 2x faster alone and 4x in a vmapped
        # batch of 64.
        n = positions.shape[0]
        xt = positions.T
        disp = (xt[:, None, :] - xt[:, :, None]).reshape(xt.shape[0], n * n)  # x_j - x_i
        if cell is not None:
            disp = cell.minimum_image(disp.T).T
        r = safe_sqrt(jnp.sum(disp * disp, axis=0))
        # static index arrays: the number of atoms is a static shape
        i = jnp.asarray(np.repeat(np.arange(n), n), jnp.int32)
        j = jnp.asarray(np.tile(np.arange(n), n), jnp.int32)
        active = jnp.asarray(~np.eye(n, dtype=bool).ravel())
        weight = 0.5
    if cutoff is not None:
        active = active & (r < cutoff)
    total = weight * jnp.sum(jax.vmap(term._edge_energy)(r, i, j, active))
    if cell is not None and graph is None:
        total = _guard_minimum_image(total, cell, cutoff, type(term).__name__)
    return total
