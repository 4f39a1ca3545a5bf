"""Primitive shapes with exact signed distances."""

from ._axisymmetric import Cylinder as Cylinder, Torus as Torus
from ._ball import AbstractBall as AbstractBall, Circle as Circle, Sphere as Sphere
from ._box import AbstractBox as AbstractBox, Box as Box, Rectangle as Rectangle
from ._capsule import Capsule as Capsule
from ._ellipse import Ellipse as Ellipse
from ._polygon import Polygon as Polygon
