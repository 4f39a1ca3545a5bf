"""Graph neural operators: kernel-integral message passing on (padded) graphs, in flax.nnx."""

from ._gno import GraphNeuralOperator as GraphNeuralOperator
from ._layer import KernelIntegralLayer as KernelIntegralLayer
from ._padding import (
    PaddedGraph as PaddedGraph,
    bucket_size as bucket_size,
    pad_graph as pad_graph,
    pad_graphs as pad_graphs,
)
