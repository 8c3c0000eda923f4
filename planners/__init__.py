"""combrl planners: problem data in, ``Plan`` out. No simulator is ever touched here.

``solve(problem, options)`` covers open/closed TSPs, TSPs with time windows, TimedTSP's deadline
problem and ColourMatch's colour problem, with the exact dynamic programmes, OR-Tools or
python-tsp. ``plan_instance`` and ``upper_bound`` work on env instances; ``run_plans`` drives
plans with the scripted controller (that module, alone here, runs the env).
"""

from .controller import ControllerParams, PlanFollower, run_plans
from .files import FormatError, read_problem, read_tsplib, read_tsptw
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
from .tasks import plan_instance, problem_for, upper_bound
from .travel import CalibratedModel, LowerBoundModel

__all__ = [
    "CalibratedModel",
    "ColourProblem",
    "ControllerParams",
    "DeadlineTSPProblem",
    "PlanFollower",
    "FormatError",
    "LowerBoundModel",
    "Plan",
    "PlanError",
    "SolverOptions",
    "TSPProblem",
    "TSPTWProblem",
    "plan_instance",
    "problem_for",
    "read_problem",
    "read_tsplib",
    "read_tsptw",
    "run_plans",
    "solve",
    "upper_bound",
]
