"""`GraphNeuralOperator`: lifting, kernel-integral layers, projection, optional readout."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
from flax import nnx
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from opifex.geometry.topology import GraphTopology

from ._layer import KernelIntegralLayer, _normals, _zeros, check_width
from ._padding import PaddedGraph

_READOUTS = (None, "sum", "mean")


class GraphNeuralOperator(nnx.Module):
    """Graph kernel network (Li et al. 2020, arXiv:2003.03485, Sec. 3):

        v_0 = P a(x),
        v_{t+1}(x) = sigma( W_t v_t(x) + (1/|N(x)|) sum_{y in N(x)} kappa_t(e(x, y)) v_t(y) ),
        u(x) = Q v_T(x),   and optionally  U = sum_x u(x)  (or the mean over real nodes),

    with an edge-conditioned kernel MLP kappa_t per layer (see `KernelIntegralLayer`); N(x)
    are the senders of the real edges y -> x.  Aggregation is a `segment_sum` over
    receivers: work and memory are O(edges), never a dense n x n.

    Node features: `nodes` (n, node_dim), or (n,) for one feature per node.  A 1-D input is
    read as one column and zero-padded to `node_dim` columns (the same as a lifting that
    reads only that feature), so `node_dim` may exceed 1 for 1-D nodes; any other width
    mismatch is a ValueError.  Edge features: (e, edge_dim), or (e,) when edge_dim == 1.

    Args:
        node_dim: input node features per node.
        hidden_dim: width h of the hidden node features.
        num_layers: number of kernel-integral layers (>= 1).
        edge_dim: edge features per edge (the kernel's input).
        rngs: `nnx.Rngs` for the initial weights.
        out_dim: output features per node (default `node_dim`).
        kernel_hidden: hidden widths of each kernel MLP; the last is the rank r of the
            kernel expansion (memory per layer O(e r h) instead of O(e h^2)).
        activation: sigma (default `nnx.gelu`, the tanh approximation).
        readout: None (per-node outputs), "sum" (extensive graph quantities such as an
            energy) or "mean" over the real nodes.
        param_dtype: dtype of the weights; the computation runs in the inputs' float dtype,
            so float32 graphs give float32 outputs.
    """

    def __init__(
        self,
        node_dim: int,
        hidden_dim: int,
        num_layers: int,
        edge_dim: int,
        rngs: nnx.Rngs,
        out_dim: int | None = None,
        kernel_hidden: int | Sequence[int] = (32, 16),
        activation: Callable[[Array], Array] = nnx.gelu,
        readout: str | None = None,
        param_dtype=jnp.float32,
    ):
        node_dim = check_width(node_dim, "node_dim")
        hidden_dim = check_width(hidden_dim, "hidden_dim")
        num_layers = check_width(num_layers, "num_layers")
        edge_dim = check_width(edge_dim, "edge_dim")
        out_dim = node_dim if out_dim is None else check_width(out_dim, "out_dim")
        if readout not in _READOUTS:
            raise ValueError(f"readout must be None, 'sum' or 'mean', got {readout!r}")
        if not callable(activation):
            raise ValueError(f"activation must be callable, got {activation!r}")
        if not isinstance(rngs, nnx.Rngs):
            raise ValueError(f"rngs must be an nnx.Rngs, got {type(rngs).__name__}")
        self.node_dim, self.hidden_dim, self.edge_dim = node_dim, hidden_dim, edge_dim
        self.out_dim, self.readout, self.activation = out_dim, readout, activation
        lift, proj = _normals(rngs, [(node_dim, hidden_dim), (hidden_dim, out_dim)], param_dtype)
        self.lift_w = lift
        self.lift_b = _zeros((hidden_dim,), param_dtype)
        self.layers = nnx.List(
            [
                KernelIntegralLayer(
                    hidden_dim,
                    edge_dim,
                    rngs,
                    kernel_hidden=kernel_hidden,
                    activation=activation,
                    param_dtype=param_dtype,
                )
                for _ in range(num_layers)
            ]
        )
        self.proj_w = proj
        self.proj_b = _zeros((out_dim,), param_dtype)

    def __call__(
        self,
        graph: GraphTopology | PaddedGraph | Float[ArrayLike, "... n f"],
        edges: Int[ArrayLike, "... e 2"] | None = None,
        edge_features: Float[ArrayLike, "... e k"] | None = None,
        edge_mask: Bool[ArrayLike, "... e"] | None = None,
        node_mask: Bool[ArrayLike, "... n"] | None = None,
    ) -> Float[Array, "... n out"] | Float[Array, "... out"]:
        """Apply the operator to one graph or a batch of padded graphs.

        Args:
            graph: a `GraphTopology`, a `PaddedGraph` (from `pad_graph` / `pad_graphs`), or
                the node features `(..., n, f)` / `(..., n)` with the arrays below.
            edges: (..., e, 2) integer (sender, receiver) rows indexing [0, n) of their own
                graph; leading axes are a batch (the same leading axes as `nodes`).
            edge_features: (..., e, edge_dim), or (..., e) when edge_dim == 1.
            edge_mask: (..., e) True for real edges (default all real).
            node_mask: (..., n) True for real nodes (default all real).  Edges touching a
                padded node are dropped, and padded nodes output zeros and are left out of
                the readout.

        Returns:
            Per-node outputs (..., n, out_dim), or (..., out_dim) with a readout.
        """
        nodes, edges, feats, edge_mask, node_mask = self._arrays(
            graph, edges, edge_features, edge_mask, node_mask
        )
        batch, (n, e) = edges.shape[:-2], (nodes.shape[-2], edges.shape[-2])
        b = math.prod(batch)
        # A batch is one graph: the disjoint union of its members, node indices offset by
        # b * n (as jraph batches graphs).  One segment_sum over all of them is cheaper than
        # vmap, whose batched scatters make the backward pass ~20x slower on CPU.
        offsets = (jnp.arange(b, dtype=jnp.int32) * n)[:, None, None]
        edges = (edges.reshape(b, e, 2) + offsets).reshape(b * e, 2)
        u = self._node_outputs(
            nodes.reshape(b * n, -1),
            edges,
            feats.reshape(b * e, -1),
            edge_mask.reshape(b * e),
            node_mask.reshape(b * n),
        ).reshape(*batch, n, self.out_dim)
        if self.readout is None:
            return u
        total = jnp.sum(u, axis=-2)
        if self.readout == "sum":
            return total
        count = jnp.sum(node_mask.astype(u.dtype), axis=-1)
        return total / jnp.maximum(count, 1.0)[..., None]

    def _node_outputs(self, nodes, edges, feats, edge_mask, node_mask):
        """Q v_T on the real nodes (zeros on padded ones), for one (union) graph."""
        n, dtype = nodes.shape[0], nodes.dtype
        senders, receivers = edges[:, 0], edges[:, 1]
        valid = edge_mask & node_mask[senders] & node_mask[receivers]
        # double where: padding may hold anything (NaN included) without reaching the
        # outputs or their gradients
        feats = jnp.where(valid[:, None], feats, 0.0)
        nodes = jnp.where(node_mask[:, None], nodes, 0.0)
        degree = jax.ops.segment_sum(valid.astype(dtype), receivers, n)
        # 1/|N(x)|: the Monte-Carlo weight of each sampled neighbour (Li et al. 2020, Sec. 3)
        deg_r = degree[receivers]
        weight = jnp.where(valid, 1.0 / jnp.where(valid, deg_r, 1.0), 0.0).astype(dtype)
        v = nodes @ self.lift_w[...].astype(dtype) + self.lift_b[...].astype(dtype)[None, :]
        for layer in self.layers:
            v = layer(v, senders, receivers, feats, weight)
        u = v @ self.proj_w[...].astype(dtype) + self.proj_b[...].astype(dtype)[None, :]
        return jnp.where(node_mask[:, None], u, 0.0)

    def _arrays(self, graph, edges, edge_features, edge_mask, node_mask):
        """Unpack and check the inputs (static shape checks, ValueError naming shapes)."""
        if isinstance(graph, GraphTopology | PaddedGraph):
            if edges is not None or edge_features is not None:
                raise ValueError("pass either a graph object or arrays, not both")
            if isinstance(graph, PaddedGraph):
                node_mask = graph.node_mask if node_mask is None else node_mask
            edge_mask = graph.edge_mask if edge_mask is None else edge_mask
            graph, edges, edge_features = graph.nodes, graph.edges, graph.edge_features
        if edges is None or edge_features is None:
            raise ValueError("edges and edge_features are required with node arrays")
        edges = jnp.asarray(edges)
        if not jnp.issubdtype(edges.dtype, jnp.integer):
            raise ValueError(f"edges must be integer node indices, got dtype {edges.dtype}")
        if edges.ndim < 2 or edges.shape[-1] != 2:
            raise ValueError(f"edges must have shape (..., e, 2), got shape {edges.shape}")
        batch, e = edges.shape[:-2], edges.shape[-2]
        nodes = jnp.asarray(graph)
        if not jnp.issubdtype(nodes.dtype, jnp.floating):
            nodes = nodes.astype(jnp.result_type(float))
        one_d = nodes.ndim == len(batch) + 1
        if one_d:
            nodes = nodes[..., None]
        if nodes.ndim != len(batch) + 2 or nodes.shape[: len(batch)] != batch:
            raise ValueError(
                f"nodes must have shape {(*batch, 'n', self.node_dim)} or {(*batch, 'n')} "
                f"to match edges {edges.shape}, got shape {jnp.shape(graph)}"
            )
        if nodes.shape[-1] != self.node_dim:
            if not (one_d and self.node_dim > 1):
                raise ValueError(
                    f"nodes must have {self.node_dim} feature columns (node_dim), got shape "
                    f"{jnp.shape(graph)}"
                )
            pad = [(0, 0)] * (nodes.ndim - 1) + [(0, self.node_dim - 1)]
            nodes = jnp.pad(nodes, pad)
        n = nodes.shape[-2]
        feats = jnp.asarray(edge_features)
        if feats.ndim == len(batch) + 1 and self.edge_dim == 1:
            feats = feats[..., None]
        if feats.shape != (*batch, e, self.edge_dim):
            raise ValueError(
                f"edge_features must have shape {(*batch, e, self.edge_dim)} (edge_dim "
                f"{self.edge_dim}), got shape {feats.shape}"
            )
        dtype = jnp.result_type(nodes.dtype, feats.dtype)
        if not jnp.issubdtype(dtype, jnp.floating):
            dtype = nodes.dtype
        edge_mask = _mask(edge_mask, (*batch, e), "edge_mask")
        node_mask = _mask(node_mask, (*batch, n), "node_mask")
        return (
            nodes.astype(dtype),
            edges.astype(jnp.int32),
            feats.astype(dtype),
            edge_mask,
            node_mask,
        )


def _mask(mask, shape: tuple[int, ...], name: str) -> Array:
    if mask is None:
        return jnp.ones(shape, bool)
    mask = jnp.asarray(mask)
    if mask.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {mask.shape}")
    return mask.astype(bool)
