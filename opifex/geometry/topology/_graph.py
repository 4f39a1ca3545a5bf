"""`GraphTopology`: node features, directed edges, edge features (optionally padded)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._numerics import as_float_array
from ._homology import spanning_forest
from ._space import TopologicalSpace, check_concrete, check_field


def _as_edges(edges: ArrayLike) -> Array:
    e = jnp.asarray(edges)
    if not jnp.issubdtype(e.dtype, jnp.integer):
        raise ValueError(f"edges must be integer node indices, got dtype {e.dtype}")
    return e.astype(jnp.int32)


class GraphTopology(TopologicalSpace):
    """A graph: `nodes` (n,) or (n, f) features, `edges` (e, 2) as (sender, receiver) rows,
    optional `edge_features` (e,) or (e, k) and an optional `edge_mask` (e,) marking real
    edges in a padded (static-capacity) edge list.

    Float arrays are differentiable leaves; the integer `edges` are leaves too, so take
    gradients with `equinox.filter_grad` (plain `jax.grad` refuses integer inputs).

    As a `TopologicalSpace` the graph is the undirected 1-complex on its n nodes: the edges
    (i, j) and (j, i) are one edge, self-loops and edges masked out by `edge_mask` are
    ignored.  Its homology is computed on the host from concrete `edges`.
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

    def undirected_edges(self) -> np.ndarray:
        """The distinct undirected edges {i, j}, i < j, as a host (m, 2) int64 array.

        Self-loops and masked-out (padding) edges are dropped; real edges must index nodes.
        """
        check_concrete(self.edges, "edges")
        e = np.asarray(self.edges, np.int64)
        if self.edge_mask is not None:
            check_concrete(self.edge_mask, "edge_mask")
            e = e[np.asarray(self.edge_mask, bool)]
        n = self.n_nodes
        bad = (e < 0) | (e >= n)
        if np.any(bad):
            row = e[np.argmax(bad.any(axis=1))].tolist()
            raise ValueError(f"edges must index the {n} nodes, got the edge {row}")
        e = np.sort(e[e[:, 0] != e[:, 1]], axis=1)
        return np.unique(e, axis=0) if len(e) else e.reshape(0, 2)

    def n_connected_components(self) -> int:
        """The number of connected components of the undirected graph (isolated nodes count)."""
        return spanning_forest(self.undirected_edges(), self.n_nodes)[0]

    def compute_betti_numbers(self, field: int = 0) -> tuple[int, ...]:
        """(beta_0, beta_1) = (components, E - V + components) of the undirected graph.

        A graph's homology is free, so the numbers are the same over every field (Hatcher,
        *Algebraic Topology*, 2002, Sec. 2.1: H_1 of a graph is free of rank E - V + c).
        `field` (0 or a prime) is validated for the common interface.  Returns (V,) when there
        is no real edge (a 0-complex), () when there are no nodes.
        """
        check_field(field)
        e = self.undirected_edges()
        c = spanning_forest(e, self.n_nodes)[0]
        if self.n_nodes == 0:
            return ()
        if len(e) == 0:
            return (c,)
        return (c, len(e) - self.n_nodes + c)

    def euler_characteristic(self) -> int:
        """chi = V - E of the undirected graph (= beta_0 - beta_1)."""
        return self.n_nodes - len(self.undirected_edges())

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
