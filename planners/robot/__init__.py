"""The planners' robot side: plans meet the MuJoCo robot here.

``plan_instance`` and ``upper_bound`` turn an env instance into a solver problem (through a
travel-time model of the robot) and return its plan or its certified bound
(``straight_line_bound``, tightened by ``bound.inertial_bound``, which sees the robot's inertia at
turns). ``controller`` (``run_plans``, ``PlanFollower``: the scripted controller drives plans
through the MuJoCo env), ``optimise`` (``optimise_episodes``: predictive sampling around that
controller, for best-known scores) and ``trajectory`` (``refine_episode``: a finished episode
retimed through a torch model of the robot; not imported here, so this package does not import
torch) sit on top. ``guided`` registers the plan-guided ids ``combrl/<Task>-Ordered-v0`` and
``combrl/<Task>-Goal-v0`` with the exact planner (``zone_order``) as their default when this
package is imported: they combine a planner with an env, so they live one layer above ``envs``.
"""

from .bound import InertialBound, inertial_bound
from .controller import ControllerParams, PlanFollower, run_plans, steer
from .guided import ortools_zone_order, register_guided_envs, zone_order
from .optimise import OptimisedEpisode, OptimiserOptions, ReplayMismatch, optimise_episodes, replay_actions
from .tasks import candidate_plans, plan_instance, problem_for, straight_line_bound, upper_bound
from .travel import CalibratedModel, LowerBoundModel

__all__ = [
    "CalibratedModel",
    "ControllerParams",
    "InertialBound",
    "LowerBoundModel",
    "OptimisedEpisode",
    "OptimiserOptions",
    "PlanFollower",
    "ReplayMismatch",
    "candidate_plans",
    "inertial_bound",
    "optimise_episodes",
    "ortools_zone_order",
    "plan_instance",
    "problem_for",
    "register_guided_envs",
    "replay_actions",
    "run_plans",
    "steer",
    "straight_line_bound",
    "upper_bound",
    "zone_order",
]

register_guided_envs()
