"""Problem containers: PDE problems on opifex geometries, quantum problems on molecules."""

from .conditions import (
    AbstractBoundaryCondition as AbstractBoundaryCondition,
    DirichletBC as DirichletBC,
    NeumannBC as NeumannBC,
    PeriodicBC as PeriodicBC,
    RobinBC as RobinBC,
)
from .problems import PDEProblem as PDEProblem, QuantumProblem as QuantumProblem
