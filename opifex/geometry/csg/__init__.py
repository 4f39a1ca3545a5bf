"""Constructive solid geometry: sharp and smooth booleans, rigid motions, scaling."""

from ._boolean import AbstractCSG as AbstractCSG
from ._boolean import Difference as Difference
from ._boolean import Intersection as Intersection
from ._boolean import Union as Union
from ._boolean import difference as difference
from ._boolean import intersection as intersection
from ._boolean import union as union
from ._posed import Posed as Posed
from ._posed import Scaled as Scaled
from ._posed import posed as posed
from ._posed import rotate as rotate
from ._posed import scaled as scaled
from ._posed import translate as translate
