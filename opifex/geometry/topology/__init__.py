"""Graph and simplicial topology."""

from ._graph import GraphTopology as GraphTopology
from ._rips import vietoris_rips as vietoris_rips
from ._simplicial import SimplicialComplex as SimplicialComplex
from ._space import TopologicalSpace as TopologicalSpace
