"""`MolecularGeometry`: atoms with symbols (static) and positions, charges (array leaves)."""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._numerics import as_float_array, safe_norm
from .._validation import finite
from ..algebra import so3_exp
from ._elements import ATOMIC_MASSES, COVALENT_RADII, VDW_RADII, atomic_numbers


def _as_symbols(symbols: Sequence[str]) -> tuple[str, ...]:
    if isinstance(symbols, str):
        raise ValueError(
            "atomic_symbols must be a sequence of element symbols such as ['O', 'H', 'H'], "
            f"got the string {symbols!r}"
        )
    out = tuple(symbols)
    bad = [s for s in out if not isinstance(s, str)]
    if bad:
        raise ValueError(f"atomic_symbols must all be strings, got {bad[0]!r}")
    return out


def _as_optional_float(x):
    return None if x is None else finite("charges")(x)


class MolecularGeometry(eqx.Module):
    """A set of atoms: `atomic_symbols` (static, case-exact) and `positions` (n, 3).

    Positions carry no unit of their own; the element table's radii are in ångström (use
    `ANGSTROM_TO_BOHR` to convert).  `charges` (optional, shape (n,)) are array leaves like
    the positions, so both can be differentiated and fitted.
    """

    atomic_symbols: tuple[str, ...] = eqx.field(static=True, converter=_as_symbols)
    positions: Float[Array, "n 3"] = eqx.field(converter=finite("positions"))
    charges: Float[Array, " n"] | None = eqx.field(default=None, converter=_as_optional_float)

    def __check_init__(self):
        n = len(self.atomic_symbols)
        if n == 0:
            raise ValueError("atomic_symbols must name at least one atom")
        atomic_numbers(self.atomic_symbols)  # ValueError naming an unknown symbol
        shape = jnp.shape(self.positions)
        if shape != (n, 3):
            raise ValueError(
                f"positions must have shape ({n}, 3) for {n} atomic_symbols, got shape {shape}"
            )
        if self.charges is not None and jnp.shape(self.charges) != (n,):
            raise ValueError(f"charges must have shape ({n},), got shape {jnp.shape(self.charges)}")

    @property
    def n_atoms(self) -> int:
        return len(self.atomic_symbols)

    @property
    def atomic_numbers(self) -> Int[Array, " n"]:
        return jnp.asarray(atomic_numbers(self.atomic_symbols))

    def _table(self, column: np.ndarray) -> Float[Array, " n"]:
        z = atomic_numbers(self.atomic_symbols)
        return jnp.asarray(column[z - 1], dtype=self.positions.dtype)

    @property
    def masses(self) -> Float[Array, " n"]:
        """Standard atomic weights (u)."""
        return self._table(ATOMIC_MASSES)

    @property
    def covalent_radii(self) -> Float[Array, " n"]:
        """Single-bond covalent radii (Å)."""
        return self._table(COVALENT_RADII)

    @property
    def vdw_radii(self) -> Float[Array, " n"]:
        """Van der Waals radii (Å)."""
        return self._table(VDW_RADII)

    def compute_distances(self) -> Float[Array, "n n"]:
        """All pairwise distances; the zero diagonal has zero (finite) gradient."""
        diff = self.positions[:, None, :] - self.positions[None, :, :]
        return safe_norm(diff)

    @property
    def centroid(self) -> Float[Array, "3"]:
        return jnp.mean(self.positions, axis=0)

    @property
    def center_of_mass(self) -> Float[Array, "3"]:
        m = self.masses
        return jnp.sum(m[:, None] * self.positions, axis=0) / jnp.sum(m)

    def translated(self, offset: Float[ArrayLike, "3"]) -> MolecularGeometry:
        """A copy moved by `offset`."""
        offset = as_float_array(offset)
        return eqx.tree_at(lambda m: m.positions, self, self.positions + offset[None, :])

    def rotated(
        self, rotation: ArrayLike, about: Float[ArrayLike, "3"] | None = None
    ) -> MolecularGeometry:
        """A copy rotated about `about` (default: the centre of mass) by a rotation vector or
        a 3x3 rotation matrix."""
        r = as_float_array(rotation)
        r = so3_exp(r) if r.shape == (3,) else r
        if r.shape != (3, 3):
            raise ValueError(
                f"rotation must be a rotation vector (3,) or matrix (3, 3), got {r.shape}"
            )
        c = self.center_of_mass if about is None else as_float_array(about)
        new = (self.positions - c[None, :]) @ r.T + c[None, :]
        return eqx.tree_at(lambda m: m.positions, self, new)
