"""fitting: differentiable optimisation on top of opifex geometries.

The solvers (shape fitting, molecular relaxation, operator training, inverse design) are
built in later milestones; this package currently provides the command-line entry point.
"""

__version__ = "0.1.0"
