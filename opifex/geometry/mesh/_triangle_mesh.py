"""`TriangleMesh`: a 2D triangulation with counter-clockwise triangles and boundary data."""

from __future__ import annotations

import os
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ._quality import TriangleQuality, summarize_quality, triangle_quality


def unique_edges(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Host-side: the sorted unique edges `(e, 2)` of triangles `(m, 3)` and how many
    triangles share each."""
    t = np.asarray(triangles, np.int64)
    all_edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    # one int64 key per edge, low * n + high, sorts like the (low, high) rows: np.unique on
    # the keys is about 10x faster than np.unique(axis=0), which sorts structured row views
    # (it was a third of `triangulate`'s time, called once per retriangulation)
    n = int(t.max()) + 1 if t.size else 1
    keys, counts = np.unique(all_edges[:, 0] * n + all_edges[:, 1], return_counts=True)
    return np.stack([keys // n, keys % n], axis=1), counts


class TriangleMesh(eqx.Module):
    """A triangle mesh of a 2D region.

    Built on the host from concrete arrays: triangles are reoriented counter-clockwise, and
    the boundary edges (those in exactly one triangle, oriented with the region on their
    left) and boundary nodes are derived.

    Attributes:
        points: `(n, 2)` node coordinates.
        triangles: `(m, 3)` int32 node indices, counter-clockwise.
        boundary_edges: `(k, 2)` int32 boundary edges, region on the left.
        boundary_nodes: `(n,)` whether a node lies on a boundary edge.
    """

    points: Float[Array, "n 2"]
    triangles: Int[Array, "m 3"]
    boundary_edges: Int[Array, "k 2"]
    boundary_nodes: Bool[Array, " n"]

    def __init__(self, points: Float[ArrayLike, "n 2"], triangles: Int[ArrayLike, "m 3"]):
        p = np.asarray(points)
        t = np.asarray(triangles)
        if p.ndim != 2 or p.shape[1] != 2 or not np.issubdtype(p.dtype, np.floating):
            raise ValueError(f"points must be a float array of shape (n, 2), got {p.shape}")
        if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
            raise ValueError(f"triangles must be an int array of shape (m, 3), got {t.shape}")
        if t.size and (t.min() < 0 or t.max() >= p.shape[0]):
            raise ValueError(f"triangles must index points 0..{p.shape[0] - 1}")
        t = t.astype(np.int64)
        u, v = p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]
        cw = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0] < 0
        t[cw] = t[cw][:, [0, 2, 1]]
        directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        undirected = np.sort(directed, axis=1)
        # int64 keys instead of np.unique(axis=0): same grouping, about 10x faster
        _, inverse, counts = np.unique(
            undirected[:, 0] * max(p.shape[0], 1) + undirected[:, 1],
            return_inverse=True,
            return_counts=True,
        )
        boundary = directed[counts[inverse.ravel()] == 1]
        nodes = np.zeros(p.shape[0], bool)
        nodes[boundary.ravel()] = True
        self.points = jnp.asarray(p)
        self.triangles = jnp.asarray(t, jnp.int32)
        self.boundary_edges = jnp.asarray(boundary, jnp.int32)
        self.boundary_nodes = jnp.asarray(nodes)

    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def n_triangles(self) -> int:
        return self.triangles.shape[0]

    def edges(self) -> Int[Array, "e 2"]:
        """Unique undirected edges `(e, 2)`, each as (low, high) index (host-side)."""
        return jnp.asarray(unique_edges(np.asarray(self.triangles))[0], jnp.int32)

    def triangle_areas(self) -> Float[Array, " m"]:
        """Area of each triangle (positive: triangles are counter-clockwise)."""
        return self.quality().area

    def area(self) -> Float[Array, ""]:
        """Total area, the sum of the triangle areas."""
        return jnp.sum(self.triangle_areas())

    def centroids(self) -> Float[Array, "m 2"]:
        """Triangle centroids."""
        return jnp.mean(self.points[self.triangles], axis=1)

    def quality(self) -> TriangleQuality:
        """Per-triangle minimum angle, radius ratio, edge ratio and area."""
        return triangle_quality(self.points, self.triangles)

    def quality_summary(self) -> dict[str, float]:
        """Min / mean of the minimum angle and radius ratio, max / mean edge ratio."""
        return summarize_quality(self.quality())

    def euler_characteristic(self) -> int:
        """V - E + F (1 - number of holes for a connected planar region)."""
        return self.n_points - int(self.edges().shape[0]) + self.n_triangles

    def to_meshio(self):
        """A `meshio.Mesh` with one "triangle" cell block (needs the optional meshio)."""
        try:
            import meshio
        except ImportError as err:
            raise ImportError("TriangleMesh.to_meshio needs meshio (pip install meshio)") from err
        return meshio.Mesh(np.asarray(self.points), [("triangle", np.asarray(self.triangles))])

    def write(self, path: str | os.PathLike, file_format: str | None = None) -> None:
        """Write with meshio (format from the extension unless `file_format`), atomically:
        to a temporary file in the same folder, then renamed over `path`."""
        mesh = self.to_meshio()
        import meshio

        # most mesh formats (VTU, VTK, Gmsh) store 3D points: pad z = 0 here rather than let
        # the writer warn and pad on its own (`to_meshio` keeps the 2D points)
        mesh.points = np.concatenate([mesh.points, np.zeros((mesh.points.shape[0], 1))], axis=1)

        path = Path(path)
        # keep the extension on the temporary name so meshio infers the same format
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{path.suffix}")
        try:
            meshio.write(tmp, mesh, file_format=file_format)
            os.replace(tmp, path)
        except BaseException:
            if tmp.exists():
                tmp.unlink()
            raise
