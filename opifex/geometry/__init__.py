"""opifex.geometry: exact, differentiable geometry for scientific machine learning."""

from ._base import AbstractGeometry as AbstractGeometry
from ._base import AbstractPrimitive as AbstractPrimitive
from ._base import BoundarySample as BoundarySample
from .csg import Difference as Difference
from .csg import Intersection as Intersection
from .csg import Posed as Posed
from .csg import Scaled as Scaled
from .csg import Union as Union
from .csg import difference as difference
from .csg import intersection as intersection
from .csg import posed as posed
from .csg import rotate as rotate
from .csg import scaled as scaled
from .csg import translate as translate
from .csg import union as union
from .shapes import Box as Box
from .shapes import Capsule as Capsule
from .shapes import Circle as Circle
from .shapes import Cylinder as Cylinder
from .shapes import Ellipse as Ellipse
from .shapes import Polygon as Polygon
from .shapes import Rectangle as Rectangle
from .shapes import Sphere as Sphere
from .shapes import Torus as Torus
