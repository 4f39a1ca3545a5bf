"""`GraphTopology`: node features, directed edges, edge features (optionally padded)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._numerics import as_float_array


def _as_edges(edges: ArrayLike) -> Array:
    e = jnp.asarray(edges)
    if not jnp.issubdtype(e.dtype, jnp.integer):
        raise ValueError(f"edges must be integer node indices, got dtype {e.dtype}")
    return e.astype(jnp.int32)


class GraphTopology(eqx.Module):
    """A graph: `nodes` (n,) or (n, f) features, `edges` (e, 2) as (sender, receiver) rows,
    optional `edge_features` (e,) or (e, k) and an optional `edge_mask` (e,) marking real
    edges in a padded (static-capacity) edge list.

    Float arrays are differentiable leaves; the integer `edges` are leaves too, so take
    gradients with `equinox.filter_grad` (plain `jax.grad` refuses integer inputs).
    """

    nodes: Float[Array, "n ..."] = eqx.field(converter=as_float_array)
    edges: Int[Array, "e 2"] = eqx.field(converter=_as_edges)
    edge_features: Float[Array, "e ..."] | None = None
    edge_mask: Bool[Array, " e"] | None = None

    def __check_init__(self):
        if self.nodes.ndim not in (1, 2):
            raise ValueError(
                f"nodes must have shape (n,) or (n, features), got shape {self.nodes.shape}"
            )
        if self.edges.ndim != 2 or self.edges.shape[1] != 2:
            raise ValueError(f"edges must have shape (e, 2), got shape {self.edges.shape}")
        e = self.edges.shape[0]
        if self.edge_features is not None and jnp.shape(self.edge_features)[:1] != (e,):
            raise ValueError(
                f"edge_features must have {e} rows (one per edge), got shape "
                f"{jnp.shape(self.edge_features)}"
            )
        if self.edge_mask is not None and jnp.shape(self.edge_mask) != (e,):
            raise ValueError(f"edge_mask must have shape ({e},), got {jnp.shape(self.edge_mask)}")

    @property
    def n_nodes(self) -> int:
        return self.nodes.shape[0]

    @property
    def n_edges(self) -> Int[Array, ""]:
        """Number of real edges (the mask's count for padded graphs)."""
        if self.edge_mask is None:
            return jnp.asarray(self.edges.shape[0])
        return jnp.sum(self.edge_mask.astype(jnp.int32))

    @property
    def senders(self) -> Int[Array, " e"]:
        return self.edges[:, 0]

    @property
    def receivers(self) -> Int[Array, " e"]:
        return self.edges[:, 1]

    def _weights(self, weights: ArrayLike | None) -> Float[Array, " e"]:
        w = jnp.ones(self.edges.shape[0], self.nodes.dtype) if weights is None else weights
        w = as_float_array(w)
        if self.edge_mask is not None:
            w = jnp.where(self.edge_mask, w, 0.0)
        return w

    def adjacency_matrix(self, weights: ArrayLike | None = None) -> Float[Array, "n n"]:
        """Dense A[i, j] = sum of the weights of edges i -> j (1 per edge by default)."""
        a = jnp.zeros((self.n_nodes, self.n_nodes), self.nodes.dtype)
        return a.at[self.senders, self.receivers].add(self._weights(weights))

    def degree(self, weights: ArrayLike | None = None) -> Float[Array, " n"]:
        """Out-degree (weighted): the number of edges leaving each node."""
        d = jnp.zeros(self.n_nodes, self.nodes.dtype)
        return d.at[self.senders].add(self._weights(weights))

    def laplacian(self, weights: ArrayLike | None = None, normalized: bool = False) -> Array:
        """L = D - A, or I - D^-1/2 A D^-1/2 when `normalized` (isolated nodes get a zero
        row and column instead of a division by zero)."""
        a = self.adjacency_matrix(weights)
        deg = jnp.sum(a, axis=1)
        if not normalized:
            return jnp.diag(deg) - a
        ok = deg > 0
        inv_sqrt = jnp.where(ok, 1.0 / jnp.sqrt(jnp.where(ok, deg, 1.0)), 0.0)
        eye = jnp.diag(ok.astype(a.dtype))
        return eye - inv_sqrt[:, None] * a * inv_sqrt[None, :]

    @classmethod
    def from_molecule(cls, molecule, cutoff: float, *, cell=None, spec=None) -> GraphTopology:
        """Radius graph of a `MolecularGeometry`: node features are the atomic numbers,
        edge features `[distance, dx, dy, dz]` (differentiable in positions and lattice);
        padded edges (with a `spec` under jit) are marked by `edge_mask`."""
        from ..molecular import radius_graph

        g = radius_graph(molecule.positions, cutoff, cell=cell, spec=spec)
        features = jnp.concatenate([g.distances[:, None], g.displacements], axis=1)
        return cls(
            nodes=molecule.atomic_numbers.astype(molecule.positions.dtype),
            edges=jnp.stack([g.senders, g.receivers], axis=1),
            edge_features=features,
            edge_mask=g.mask,
        )
