"""Data-parallel fits: the points axis split over devices with `jax.sharding`.

Every residual of a fit depends on one point, so the residual vector, its Jacobian rows and
the distance metrics shard along the points axis with no communication; the only cross-device
traffic is the reduction of the p x p normal matrix J^T J and of J^T r (p = number of fitted
parameters, a handful), an all-reduce XLA's SPMD partitioner inserts by itself (Xu et al.
2021, "GSPMD: General and Scalable Parallelization for ML Computation Graphs", sec. 3).  So
`fit_shape(geometry, shard_points(points))` is the whole recipe: the compiled solve is
specialised to the layout of its inputs (the cache key includes their sharding).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from jaxtyping import Array, ArrayLike, Float

POINTS_AXIS = "points"


def points_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D device mesh whose single axis is named `"points"` (default: all devices)."""
    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise ValueError("devices must name at least one device")
    return Mesh(np.asarray(devs), (POINTS_AXIS,))


def shard_points(
    points: Float[ArrayLike, "n dim"], mesh: Mesh | None = None, axis: str = POINTS_AXIS
) -> Float[Array, "n dim"]:
    """`points` placed on `mesh`, split along its first axis (`NamedSharding(mesh, P(axis))`).

    Args:
        points: `(n, dim)` array; n must be a multiple of the mesh axis size (padding would
            add residuals and change the fit, so it is refused rather than done silently).
        mesh: a device mesh with an axis named `axis` (default `points_mesh()`).
        axis: the mesh axis the points are split over.

    Returns:
        The same values as a global `jax.Array` sharded over the devices of `mesh`.
    """
    mesh = points_mesh() if mesh is None else mesh
    if axis not in mesh.axis_names:
        raise ValueError(f"mesh must have an axis named {axis!r}, got {mesh.axis_names}")
    x = jnp.asarray(points)
    if x.ndim != 2:
        raise ValueError(f"points must have shape (n, dim), got {x.shape}")
    size = mesh.shape[axis]
    if x.shape[0] % size:
        raise ValueError(
            f"points must have a multiple of {size} rows to split over {size} devices, got "
            f"{x.shape[0]}"
        )
    return jax.device_put(x, NamedSharding(mesh, PartitionSpec(axis, None)))
