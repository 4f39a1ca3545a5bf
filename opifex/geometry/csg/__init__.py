"""Constructive solid geometry: sharp and smooth booleans, rigid motions, scaling, tags."""

from ._ball_union import BallUnion as BallUnion
from ._boolean import (
    AbstractCSG as AbstractCSG,
    Difference as Difference,
    Intersection as Intersection,
    Union as Union,
    difference as difference,
    intersection as intersection,
    union as union,
)
from ._posed import (
    Posed as Posed,
    Scaled as Scaled,
    posed as posed,
    rotate as rotate,
    scaled as scaled,
    translate as translate,
)
from ._smooth import (
    SmoothDifference as SmoothDifference,
    SmoothIntersection as SmoothIntersection,
    SmoothUnion as SmoothUnion,
    smooth_difference as smooth_difference,
    smooth_intersection as smooth_intersection,
    smooth_min as smooth_min,
    smooth_union as smooth_union,
)
from ._tagged import (
    Tagged as Tagged,
    boundary_tags as boundary_tags,
    tag as tag,
    tagged_boundary_quadrature as tagged_boundary_quadrature,
)
