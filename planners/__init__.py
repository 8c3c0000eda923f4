"""combrl planners: problem data in, ``Plan`` out.

Two rooms. This package is the solvers: ``solve(problem, options)`` covers open/closed TSPs, TSPs
with time windows, TimedTSP's deadline problem and ColourMatch's colour problem, with the exact
dynamic programmes, OR-Tools or python-tsp, and ``read_problem`` reads TSPLIB / TSPTW files. The
solvers see problem data only, so importing this package loads neither MuJoCo nor Gymnasium
(the exact and OR-Tools backends, imported when ``solve`` first needs them, read TimedTSP's
deadline rule and ColourMatch's colour rule from ``combrl.envs.rules``).

The robot's side is :mod:`combrl.planners.robot`: travel-time models, certified bounds, the
scripted controller, the episode optimisers and retiming, and ``plan_instance`` /
``upper_bound``, which turn an env instance into a problem and its plan or bound.
"""

from .files import FormatError, read_problem, read_tsplib, read_tsptw
from .problems import (
    ColourProblem,
    DeadlineTSPProblem,
    Plan,
    PlanError,
    PlanInterrupted,
    SolverOptions,
    TSPProblem,
    TSPTWProblem,
)
from .solve import solve

__all__ = [
    "ColourProblem",
    "DeadlineTSPProblem",
    "FormatError",
    "Plan",
    "PlanError",
    "PlanInterrupted",
    "SolverOptions",
    "TSPProblem",
    "TSPTWProblem",
    "read_problem",
    "read_tsplib",
    "read_tsptw",
    "solve",
]
