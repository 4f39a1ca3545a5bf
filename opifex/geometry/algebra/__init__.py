"""Matrix Lie groups SO(2), SE(2), SO(3), SE(3) and rotation helpers.

Group objects carry no data: elements are plain matrices, so `SO3Group().compose(R1, R2)` is
`R1 @ R2` and everything batches over leading dimensions.
"""

from ._lie import AbstractMatrixLieGroup as AbstractMatrixLieGroup
from ._planar import SE2Group as SE2Group, SO2Group as SO2Group
from ._rotations import hat3 as hat3, rotation_matrix_2d as rotation_matrix_2d, so3_exp as so3_exp
from ._se3 import SE3Group as SE3Group
from ._so3 import SO3Group as SO3Group
