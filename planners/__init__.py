"""combrl planners: problem data in, ``Plan`` out. No simulator is ever touched here."""

from .problems import (
    ColourProblem,
    DeadlineTSPProblem,
    Plan,
    PlanError,
    SolverOptions,
    TSPProblem,
    TSPTWProblem,
)
from .solve import solve

__all__ = [
    "ColourProblem",
    "DeadlineTSPProblem",
    "Plan",
    "PlanError",
    "SolverOptions",
    "TSPProblem",
    "TSPTWProblem",
    "solve",
]
