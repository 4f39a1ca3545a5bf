"""Lie-group utilities (rotations)."""

from ._rotations import hat3 as hat3
from ._rotations import rotation_matrix_2d as rotation_matrix_2d
from ._rotations import so3_exp as so3_exp
