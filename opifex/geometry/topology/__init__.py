"""Graph and simplicial topology."""

from ._graph import GraphTopology as GraphTopology
