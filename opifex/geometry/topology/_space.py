"""`TopologicalSpace`: the interface shared by every space whose homology we can compute."""

from __future__ import annotations

import abc
import numbers

import equinox as eqx
import jax

# The Mersenne prime 2^31 - 1: the field used for rational Betti numbers (see
# `check_field`).  Products of two residues stay below 2^62, inside a machine word.
RATIONAL_PRIME = 2_147_483_647


def _is_prime(p: int) -> bool:
    if p < 2:
        return False
    if p % 2 == 0:
        return p == 2
    f = 3
    while f * f <= p:
        if p % f == 0:
            return False
        f += 2
    return True


def check_field(field) -> int:
    """Validate a coefficient field: 0 (the rationals Q) or a prime p (Z/p).

    Returns the prime the ranks are computed over: p itself, or `RATIONAL_PRIME` for Q.
    """
    if isinstance(field, bool) or not isinstance(field, numbers.Integral):
        raise ValueError(f"field must be 0 (the rationals) or a prime p (Z/p), got {field!r}")
    field = int(field)
    if field == 0:
        return RATIONAL_PRIME
    # trial division is fine up to ~10^12; a larger field only costs the check
    if not _is_prime(field):
        raise ValueError(f"field must be 0 (the rationals) or a prime p (Z/p), got {field}")
    return field


def check_concrete(x, name: str) -> None:
    """Homology is computed on the host: refuse traced combinatorial data with a clear error."""
    if isinstance(x, jax.core.Tracer):
        raise ValueError(
            f"{name} must be concrete (not traced) to compute homology: Betti numbers are "
            "data-dependent integers computed on the host, outside jit/vmap/grad"
        )


class TopologicalSpace(eqx.Module):
    """A space with computable homology: Betti numbers, Euler characteristic, components.

    The combinatorial invariants are data-dependent integers, so they are computed on the host
    (NumPy) and returned as Python ints; they cannot be traced under `jit`.  Subclasses:
    `SimplicialComplex` and `GraphTopology` (a graph as an undirected 1-complex).
    """

    @abc.abstractmethod
    def compute_betti_numbers(self, field: int = 0) -> tuple[int, ...]:
        """Betti numbers (beta_0, ..., beta_dim), one per dimension up to the top one.

        Args:
            field: 0 for the rationals Q, or a prime p for Z/p.

        Returns:
            A tuple of Python ints; beta_k = dim H_k(X; field).
        """

    @abc.abstractmethod
    def euler_characteristic(self) -> int:
        """The Euler characteristic chi = sum_k (-1)^k n_k (n_k cells of dimension k)."""

    @abc.abstractmethod
    def n_connected_components(self) -> int:
        """The number of connected components (= beta_0 over any field)."""
