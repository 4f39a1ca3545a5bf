"""Measure-uniform sampling helpers (rejection with static shapes, CSG boundary sampling)."""

from ._rejection import bounding_box_interior as bounding_box_interior
from ._rejection import bounding_box_interior_with_measure as bounding_box_interior_with_measure
from ._rejection import csg_boundary_quadrature as csg_boundary_quadrature
from ._rejection import rejection_fill as rejection_fill
