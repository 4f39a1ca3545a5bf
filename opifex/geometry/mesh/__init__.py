"""Meshing: structured grids, adaptive quadtrees/octrees, DistMesh triangle meshes, quality."""

from ._adaptive import AdaptiveTree as AdaptiveTree, adaptive_refinement as adaptive_refinement
from ._corners import find_corners as find_corners, project_to_boundary as project_to_boundary
from ._distmesh import MeshStats as MeshStats, triangulate as triangulate
from ._grid import (
    GeometryGrid as GeometryGrid,
    geometry_grid as geometry_grid,
    structured_grid as structured_grid,
)
from ._quality import (
    TriangleQuality as TriangleQuality,
    summarize_quality as summarize_quality,
    triangle_quality as triangle_quality,
)
from ._triangle_mesh import TriangleMesh as TriangleMesh
