"""Primitive shapes with exact signed distances."""

from ._axisymmetric import Cylinder as Cylinder
from ._axisymmetric import Torus as Torus
from ._ball import AbstractBall as AbstractBall
from ._ball import Circle as Circle
from ._ball import Sphere as Sphere
from ._box import AbstractBox as AbstractBox
from ._box import Box as Box
from ._box import Rectangle as Rectangle
from ._capsule import Capsule as Capsule
from ._ellipse import Ellipse as Ellipse
from ._polygon import Polygon as Polygon
