"""combrl planners: problem data in, ``Plan`` out.

``solve(problem, options)`` covers open/closed TSPs, TSPs with time windows, TimedTSP's deadline
problem and ColourMatch's colour problem, with the exact dynamic programmes, OR-Tools or
python-tsp; the solvers see problem data only, never a simulator. ``plan_instance`` and
``upper_bound`` work on env instances. Three modules combine plans with the env, one layer above
it: ``controller`` (``run_plans``, ``PlanFollower``: the scripted controller drives plans through
the MuJoCo env), ``optimise`` (``optimise_episodes``: predictive sampling around that controller
in the env, for best-known scores) and ``guided``, which registers the plan-guided ids ``combrl/<Task>-Ordered-v0``
and ``combrl/<Task>-Goal-v0`` with the exact planner (``zone_order``) as their default when this
package is imported.
"""

from .controller import ControllerParams, PlanFollower, run_plans, steer
from .files import FormatError, read_problem, read_tsplib, read_tsptw
from .guided import register_guided_envs, zone_order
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
from .tasks import candidate_plans, plan_instance, problem_for, upper_bound
from .travel import CalibratedModel, LowerBoundModel

__all__ = [
    "CalibratedModel",
    "ColourProblem",
    "ControllerParams",
    "DeadlineTSPProblem",
    "PlanFollower",
    "FormatError",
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
    "optimise_episodes",
    "read_tsptw",
    "register_guided_envs",
    "replay_actions",
    "run_plans",
    "solve",
    "steer",
    "upper_bound",
    "zone_order",
]

register_guided_envs()
