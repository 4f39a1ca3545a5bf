"""Measure-uniform sampling helpers (rejection with static shapes, CSG boundary sampling)."""

from ._measure import (
    band_boundary_measure_estimate as band_boundary_measure_estimate,
    box_measure_estimate as box_measure_estimate,
    csg_boundary_measure_estimate as csg_boundary_measure_estimate,
    csg_measure_estimate as csg_measure_estimate,
)
from ._pieces import boundary_candidates as boundary_candidates
from ._rejection import (
    band_boundary_quadrature as band_boundary_quadrature,
    bounding_box_interior as bounding_box_interior,
    bounding_box_interior_with_measure as bounding_box_interior_with_measure,
    csg_boundary_quadrature as csg_boundary_quadrature,
    rejection_fill as rejection_fill,
)
