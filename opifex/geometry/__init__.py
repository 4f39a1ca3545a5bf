"""opifex.geometry: exact, differentiable geometry for scientific machine learning."""

from ._base import (
    AbstractGeometry as AbstractGeometry,
    AbstractPrimitive as AbstractPrimitive,
    BoundarySample as BoundarySample,
    MeasureEstimate as MeasureEstimate,
)
from .csg import (
    BallUnion as BallUnion,
    Difference as Difference,
    Intersection as Intersection,
    Posed as Posed,
    Scaled as Scaled,
    SmoothDifference as SmoothDifference,
    SmoothIntersection as SmoothIntersection,
    SmoothUnion as SmoothUnion,
    Tagged as Tagged,
    Union as Union,
    boundary_tags as boundary_tags,
    difference as difference,
    intersection as intersection,
    posed as posed,
    rotate as rotate,
    scaled as scaled,
    smooth_difference as smooth_difference,
    smooth_intersection as smooth_intersection,
    smooth_union as smooth_union,
    tag as tag,
    tagged_boundary_quadrature as tagged_boundary_quadrature,
    translate as translate,
    union as union,
)
from .molecular import (
    MolecularGeometry as MolecularGeometry,
    PeriodicCell as PeriodicCell,
    allocate_radius_graph as allocate_radius_graph,
    create_computational_domain_with_molecular_exclusion as create_computational_domain_with_molecular_exclusion,  # noqa: E501
    radius_graph as radius_graph,
)
from .shapes import (
    Box as Box,
    Capsule as Capsule,
    Circle as Circle,
    Cylinder as Cylinder,
    Ellipse as Ellipse,
    Polygon as Polygon,
    Rectangle as Rectangle,
    Sphere as Sphere,
    Torus as Torus,
)
