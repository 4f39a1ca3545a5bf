"""Measure-uniform sampling helpers (rejection with static shapes, CSG boundary sampling)."""

from ._rejection import (
    band_boundary_quadrature as band_boundary_quadrature,
    bounding_box_interior as bounding_box_interior,
    bounding_box_interior_with_measure as bounding_box_interior_with_measure,
    csg_boundary_quadrature as csg_boundary_quadrature,
    rejection_fill as rejection_fill,
)
