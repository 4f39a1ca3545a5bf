"""The energy interface shared by every term, sums of terms and user callables.

An energy is an equinox module called as `energy(positions, cell=None, graph=None)`; its
parameters are array leaves (differentiable, so force-field parameters can be fitted) and its
`cutoff` is static configuration: the interaction range a caller needs when it builds a
`RadiusGraph` for periodic or large systems (None when the term needs no graph).
"""

import abc
import numbers
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from opifex.geometry._numerics import as_float_array
from opifex.geometry._validation import is_traced
from opifex.geometry.molecular import PeriodicCell, RadiusGraph


def check_call(positions, cell, graph) -> Array:
    """Validate the arguments of an energy call (static facts only) and return positions."""
    positions = as_float_array(positions)
    if positions.ndim != 2 or positions.shape[1] not in (2, 3):
        raise ValueError(
            f"positions must have shape (n, 3) or (n, 2), got shape {tuple(positions.shape)}"
        )
    if cell is not None:
        if not isinstance(cell, PeriodicCell):
            raise ValueError(f"cell must be a PeriodicCell or None, got {type(cell).__name__}")
        if cell.dim != positions.shape[1]:
            raise ValueError(f"cell is {cell.dim}D but positions are {positions.shape[1]}D")
    if graph is not None:
        if not isinstance(graph, RadiusGraph):
            raise ValueError(f"graph must be a RadiusGraph or None, got {type(graph).__name__}")
        if graph.shifts.shape[-1] != positions.shape[1]:
            raise ValueError(
                f"graph is {graph.shifts.shape[-1]}D but positions are {positions.shape[1]}D"
            )
    return positions


def nan_unless_finite(total: Array, positions: Array, cell: PeriodicCell | None) -> Array:
    """`total`, or NaN when a position (or the lattice) is not finite.

    A NaN atom has no neighbours within any cutoff (every comparison with NaN is False), so
    without this a pair sum would quietly drop it and return a plausible number.
    """
    ok = jnp.all(jnp.isfinite(positions))
    if cell is not None:
        ok = ok & jnp.all(jnp.isfinite(cell.lattice_vectors))
    return jnp.where(ok, total, jnp.nan)


def check_cutoff(x) -> float | None:
    """Converter for a static interaction range: None, or a positive finite Python float."""
    if x is None:
        return None
    message = f"cutoff must be a positive float or None, got {x!r}"
    if is_traced(x) or isinstance(x, bool | str | bytes) or np.ndim(x) != 0:
        # the range sizes neighbour graphs on the host, so it must be static
        raise ValueError(message)
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise ValueError(message) from None
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"cutoff must be a positive float or None, got {x!r}")
    return value


def check_indices(index: Array, n_atoms: int, name: str) -> None:
    """Indices into the atoms must lie in [0, n_atoms) (checked when concrete: jnp indexing
    would otherwise clamp silently)."""
    if is_traced(index) or index.size == 0:
        return
    idx = np.asarray(index)
    if idx.min() < 0 or idx.max() >= n_atoms:
        raise ValueError(
            f"{name} must index atoms 0..{n_atoms - 1}, got indices in "
            f"[{int(idx.min())}, {int(idx.max())}]"
        )


class AbstractEnergy(eqx.Module):
    """A potential energy E(positions, cell) of a set of atoms.

    Subclasses provide `cutoff` (a static float or None) and `__call__`.  `a + b` builds a
    `Sum`; a plain callable `fn(positions, cell)` may stand on either side of the `+`.
    """

    # not a string annotation (no `from __future__ import annotations` here): equinox only
    # recognises an evaluated AbstractVar, and would otherwise make `cutoff` a real field
    # that comes first in every subclass's __init__
    cutoff: eqx.AbstractVar[float | None]

    @abc.abstractmethod
    def __call__(
        self,
        positions: Float[ArrayLike, "n d"],
        cell: PeriodicCell | None = None,
        graph: RadiusGraph | None = None,
    ) -> Float[Array, ""]:
        """The energy.

        Args:
            positions: (n, d) Cartesian coordinates, d = 2 or 3.
            cell: the periodic cell, or None for an open system.
            graph: edges from `radius_graph(positions, r, cell=cell, spec=spec)` with
                r >= `cutoff`; only its senders, receivers, shifts and mask are used
                (distances are recomputed from `positions` and `cell`).

        Returns:
            The scalar energy.
        """

    def __add__(self, other) -> "Sum":
        return Sum((self, other))

    def __radd__(self, other) -> "AbstractEnergy":
        # the builtin sum() starts from the integer 0
        if isinstance(other, numbers.Number) and other == 0:
            return self
        return Sum((other, self))


class Sum(AbstractEnergy):
    """The sum of several energy terms, all called with the same cell and graph.

    Nested sums are flattened; `cutoff` is the largest cutoff of the members (None if none
    has one), so one graph built with it serves every member (each pair term masks edges by
    its own cutoff).
    """

    terms: tuple[AbstractEnergy, ...]

    def __init__(self, terms: Sequence[AbstractEnergy | Callable]):
        """Args:
        terms: energies or callables `fn(positions, cell) -> scalar` (wrapped by
            `as_energy`); at least one.
        """
        if isinstance(terms, AbstractEnergy) or not isinstance(terms, Sequence):
            raise ValueError(f"terms must be a sequence of energies, got {type(terms).__name__}")
        flat: list[AbstractEnergy] = []
        for term in terms:
            term = as_energy(term)
            flat.extend(term.terms if isinstance(term, Sum) else (term,))
        if not flat:
            raise ValueError("terms must contain at least one energy")
        self.terms = tuple(flat)

    @property
    def cutoff(self) -> float | None:
        cutoffs = [t.cutoff for t in self.terms if t.cutoff is not None]
        return max(cutoffs) if cutoffs else None

    def __call__(self, positions, cell=None, graph=None):
        positions = check_call(positions, cell, graph)
        # a loop over the (few, static) terms, not over atoms
        total = self.terms[0](positions, cell, graph)
        for term in self.terms[1:]:
            total = total + term(positions, cell, graph)
        return total


class FromFunction(AbstractEnergy):
    """A user energy `fn(positions, cell) -> scalar` (the graph is not passed on).

    `fn` is a pytree leaf: a plain function is static under `eqx.filter_jit`, and an equinox
    module's array leaves stay trainable.
    """

    fn: Callable

    def __check_init__(self):
        if not callable(self.fn):
            raise ValueError(f"fn must be callable, got {type(self.fn).__name__}")

    @property
    def cutoff(self) -> None:
        return None

    def __call__(self, positions, cell=None, graph=None):
        positions = check_call(positions, cell, graph)
        out = jnp.asarray(self.fn(positions, cell))
        if out.shape != ():
            raise ValueError(f"fn must return a scalar energy, got shape {out.shape}")
        return out


def as_energy(x: AbstractEnergy | Callable) -> AbstractEnergy:
    """An energy as given, or a callable `fn(positions, cell)` wrapped in `FromFunction`."""
    if isinstance(x, AbstractEnergy):
        return x
    if callable(x):
        return FromFunction(x)
    raise ValueError(
        f"energy must be an AbstractEnergy or a callable fn(positions, cell), got "
        f"{type(x).__name__}"
    )


def forces(
    energy: AbstractEnergy | Callable,
    positions: Float[ArrayLike, "n d"],
    cell: PeriodicCell | None = None,
    graph: RadiusGraph | None = None,
) -> Float[Array, "n d"]:
    """Forces -dE/dx on every atom (reverse-mode gradient of the energy).

    Args:
        energy: an energy or a callable `fn(positions, cell)`.
        positions: (n, d) coordinates.
        cell: periodic cell or None.
        graph: radius graph or None, as for the energy call.

    Returns:
        (n, d) forces.
    """
    energy = as_energy(energy)
    positions = check_call(positions, cell, graph)
    return -jax.grad(lambda x: energy(x, cell, graph))(positions)
