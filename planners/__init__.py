"""combrl planners: problem data in, ``Plan`` out.

``solve(problem, options)`` covers open/closed TSPs, TSPs with time windows, TimedTSP's deadline
problem and ColourMatch's colour problem, with the exact dynamic programmes, OR-Tools or
python-tsp; the solvers see problem data only, never a simulator. ``plan_instance`` and
``upper_bound`` work on env instances (the bound: ``straight_line_bound``, tightened by
``bound.inertial_bound``, which sees the robot's inertia at turns). Three modules combine plans
with the env, one layer above it: ``controller`` (``run_plans``, ``PlanFollower``: the scripted
controller drives plans through the MuJoCo env), ``optimise`` (``optimise_episodes``: predictive
sampling around that controller in the env, for best-known scores), ``trajectory``
(``refine_episode``: a finished episode retimed through a torch model of the robot, then run in
the env; not imported here, so ``import planners`` does not import torch) and ``guided``, which
registers the plan-guided ids ``combrl/<Task>-Ordered-v0`` and ``combrl/<Task>-Goal-v0`` with the
exact planner (``zone_order``) as their default when this package is imported.
"""

from .bound import InertialBound, inertial_bound
from .controller import ControllerParams, PlanFollower, run_plans, steer
from .files import FormatError, read_problem, read_tsplib, read_tsptw
from .guided import ortools_zone_order, register_guided_envs, zone_order
from .optimise import OptimisedEpisode, OptimiserOptions, ReplayMismatch, optimise_episodes, replay_actions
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
from .tasks import candidate_plans, plan_instance, problem_for, straight_line_bound, upper_bound
from .travel import CalibratedModel, LowerBoundModel

__all__ = [
    "CalibratedModel",
    "ColourProblem",
    "ControllerParams",
    "DeadlineTSPProblem",
    "PlanFollower",
    "FormatError",
    "InertialBound",
    "LowerBoundModel",
    "OptimisedEpisode",
    "OptimiserOptions",
    "Plan",
    "PlanError",
    "ReplayMismatch",
    "SolverOptions",
    "TSPProblem",
    "TSPTWProblem",
    "plan_instance",
    "problem_for",
    "read_problem",
    "read_tsplib",
    "candidate_plans",
    "inertial_bound",
    "optimise_episodes",
    "read_tsptw",
    "register_guided_envs",
    "replay_actions",
    "run_plans",
    "solve",
    "steer",
    "straight_line_bound",
    "upper_bound",
    "ortools_zone_order",
    "zone_order",
]

register_guided_envs()
