"""Lie-group utilities (rotations)."""

from ._rotations import hat3 as hat3, rotation_matrix_2d as rotation_matrix_2d, so3_exp as so3_exp
