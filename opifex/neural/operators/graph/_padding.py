"""Padding graphs to static capacity buckets, so graphs of different sizes share one compile.

Under `jit` every distinct array shape is a new compilation.  Rounding the node and edge
counts up to the next power of two bounds the number of shapes a stream of graphs can take
(log2 of the size range) while wasting at most half of each padded array.  Padding is marked
by masks, and the operator makes padded entries contribute exactly nothing.

The padding itself runs on the host (NumPy) with concrete graphs: the capacities are static
sizes chosen before the jitted call, as for `allocate_radius_graph`.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from opifex.geometry.topology import GraphTopology


class PaddedGraph(eqx.Module):
    """Graph arrays of static capacity with masks: `nodes` (..., n, f) or (..., n), `edges`
    (..., e, 2) (sender, receiver) rows, `edge_features` (..., e, k), `edge_mask` (..., e)
    and `node_mask` (..., n) marking the real entries.  Leading axes, if any, are a batch.

    Padded edges are self-loops on node 0 with zero features; padded nodes are zero rows.
    """

    nodes: Float[Array, "... n *f"]
    edges: Int[Array, "... e 2"]
    edge_features: Float[Array, "... e k"]
    edge_mask: Bool[Array, "... e"]
    node_mask: Bool[Array, "... n"]

    @property
    def n_nodes(self) -> Int[Array, "..."]:
        """Number of real nodes (per graph of a batch)."""
        return jnp.sum(self.node_mask.astype(jnp.int32), axis=-1)

    @property
    def n_edges(self) -> Int[Array, "..."]:
        """Number of real edges (per graph of a batch)."""
        return jnp.sum(self.edge_mask.astype(jnp.int32), axis=-1)


def bucket_size(n: int, minimum: int = 8) -> int:
    """Smallest power of two >= max(n, minimum): the capacity bucket of a size n."""
    n = max(int(n), int(minimum), 1)
    return 1 << (n - 1).bit_length()


def _host_arrays(graph: GraphTopology):
    if not isinstance(graph, GraphTopology):
        raise ValueError(f"graph must be a GraphTopology, got {type(graph).__name__}")
    if graph.edge_features is None:
        raise ValueError("graph.edge_features is required (the kernel is conditioned on them)")
    nodes = np.asarray(graph.nodes)  # 1-D nodes stay 1-D: the operator reads them as such
    edges = np.asarray(graph.edges, np.int32)
    feats = np.asarray(graph.edge_features)
    feats = feats[:, None] if feats.ndim == 1 else feats
    mask = np.ones(len(edges), bool) if graph.edge_mask is None else np.asarray(graph.edge_mask)
    return nodes, edges, feats, mask.astype(bool)


def pad_graph(
    graph: GraphTopology, n_nodes: int | None = None, n_edges: int | None = None
) -> PaddedGraph:
    """Pad a concrete graph to `n_nodes` nodes and `n_edges` edges (host-side NumPy).

    Args:
        graph: a `GraphTopology` with `edge_features`; 1-D node features stay 1-D, 1-D edge
            features become one column; an existing `edge_mask` is kept (its masked edges
            stay masked).
        n_nodes: node capacity, >= the graph's node count (default `bucket_size(n)`).
        n_edges: edge capacity, >= the graph's edge count (default `bucket_size(e)`).

    Returns:
        A `PaddedGraph` whose first n nodes and e edges are the graph's.
    """
    nodes, edges, feats, mask = _host_arrays(graph)
    n, e = len(nodes), len(edges)
    n_nodes = bucket_size(n) if n_nodes is None else int(n_nodes)
    n_edges = bucket_size(e) if n_edges is None else int(n_edges)
    if n_nodes < max(n, 1):
        raise ValueError(f"n_nodes must be >= the graph's {n} nodes (and >= 1), got {n_nodes}")
    if n_edges < e:
        raise ValueError(f"n_edges must be >= the graph's {e} edges, got {n_edges}")
    out_nodes = np.zeros((n_nodes, *nodes.shape[1:]), nodes.dtype)
    out_nodes[:n] = nodes
    out_edges = np.zeros((n_edges, 2), np.int32)
    out_edges[:e] = edges
    out_feats = np.zeros((n_edges, feats.shape[1]), feats.dtype)
    out_feats[:e] = feats
    out_mask = np.zeros(n_edges, bool)
    out_mask[:e] = mask
    node_mask = np.arange(n_nodes) < n
    return PaddedGraph(
        jnp.asarray(out_nodes),
        jnp.asarray(out_edges),
        jnp.asarray(out_feats),
        jnp.asarray(out_mask),
        jnp.asarray(node_mask),
    )


def pad_graphs(
    graphs: Sequence[GraphTopology], n_nodes: int | None = None, n_edges: int | None = None
) -> PaddedGraph:
    """Pad several graphs to one capacity and stack them along a leading batch axis.

    The default capacities are the buckets of the largest node and edge counts.  All graphs
    must have the same number of node and edge feature columns.
    """
    if len(graphs) == 0:
        raise ValueError("graphs must be a non-empty sequence of GraphTopology")
    host = [_host_arrays(g) for g in graphs]
    n_max = max(len(h[0]) for h in host)
    e_max = max(len(h[1]) for h in host)
    n_nodes = bucket_size(n_max) if n_nodes is None else n_nodes
    n_edges = bucket_size(e_max) if n_edges is None else n_edges
    widths = {(h[0].shape[1:], h[2].shape[1]) for h in host}
    if len(widths) != 1:
        raise ValueError(
            f"graphs must share node and edge feature widths, got (node, edge) widths {widths}"
        )
    padded = [pad_graph(g, n_nodes, n_edges) for g in graphs]
    return PaddedGraph(
        *(jnp.stack(leaves) for leaves in zip(*(_fields(p) for p in padded), strict=True))
    )


def _fields(p: PaddedGraph) -> tuple[Array, ...]:
    return p.nodes, p.edges, p.edge_features, p.edge_mask, p.node_mask
