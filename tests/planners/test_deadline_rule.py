"""The planners' TimedTSP deadline logic against the env's own rules, on random small instances.

The planners never step an env: the exact programme, the OR-Tools replay (``deadline_prefix``) and
the refinement's scores (``score_orders``) each decide from predicted entry times which entries
count. Here every such decision is checked against what ``envs.rules.step`` really rewards when
the robot is placed on each zone at its entry step (and parked away from all zones otherwise).
Travel times are small whole steps and deadlines small integers, so that entries often fall
exactly on a deadline, where an off-by-one in the rule shows.
"""

import itertools

import numpy as np

from combrl.envs import Instance, rules
from combrl.planners import DeadlineTSPProblem
from combrl.planners._ortools import deadline_prefix
from combrl.planners.exact import solve_deadline
from combrl.planners.robot.turn_search import score_orders

PARK = np.array([0.0, 2.5])
"""Where the robot waits between entries: more than a zone radius from every zone."""


def line_zones(n: int) -> np.ndarray:
    """[n, 2] zone centres 0.6 m apart: the robot on one is inside no other."""
    return np.stack([np.linspace(-2.5, -2.5 + 0.6 * (n - 1), n), np.zeros(n)], axis=1)


def play(deadlines, orders, entry_steps) -> tuple[np.ndarray, np.ndarray]:
    """Step the env's rules for a batch of visit orders; (rewarded entries, step of the last one).

    ``deadlines`` [N]; ``orders`` [B, K] zones; ``entry_steps`` [B, K] the whole step (>= 1,
    increasing along a row) at which the robot stands on each. Rewards count until the episode ends.
    """
    orders, entry_steps = np.atleast_2d(orders), np.atleast_2d(entry_steps)
    b, n = len(orders), len(deadlines)
    zones = line_zones(n)
    state = rules.TaskState(
        task="TimedTSP",
        t=np.zeros(b, dtype=np.int64),
        zones=np.broadcast_to(zones, (b, n, 2)),
        visited=np.zeros((b, n), dtype=bool),
        deadlines=np.broadcast_to(np.asarray(deadlines, dtype=np.int64), (b, n)),
    )
    rewarded = np.zeros(b, dtype=np.int64)
    last = np.zeros(b, dtype=np.int64)
    live = np.ones(b, dtype=bool)
    for step in range(1, int(entry_steps.max(initial=0)) + 1):
        xy = np.tile(PARK, (b, 1))
        row, k = np.nonzero(entry_steps == step)
        xy[row] = zones[orders[row, k]]
        state, out = rules.step(state, xy)
        hit = live & (out.reward_dense > 0)
        rewarded += hit
        last = np.where(hit, step, last)
        live &= ~(out.terminated | out.truncated)
    return rewarded, last


def random_case(rng, n: int) -> tuple[np.ndarray, np.ndarray]:
    """[n + 1, n + 1] whole-step travel times (node 0 the start) and [n] zone deadlines."""
    travel = rng.integers(1, 6, size=(n + 1, n + 1))
    deadlines = rng.integers(0, 4 * n + 2, size=n)
    return travel, deadlines


def entry_steps(travel, orders) -> np.ndarray:
    """[B, K] entry steps of zone orders [B, K], leaving the start at step 0 without waiting."""
    nodes = np.concatenate([np.zeros((len(orders), 1), dtype=np.int64), np.asarray(orders) + 1], axis=1)
    return np.cumsum(travel[nodes[:, :-1], nodes[:, 1:]], axis=1)


class StepModel:
    """A travel model for ``score_orders`` that predicts the whole-step times of ``travel``."""

    def __init__(self, travel):
        self.travel = travel

    def arrival_times(self, instance, orders):
        return entry_steps(self.travel, orders).astype(np.float64)


def test_planners_count_exactly_the_entries_the_env_rewards():
    rng = np.random.default_rng(2024)
    ties = partial = 0
    for _ in range(300):
        n = int(rng.integers(1, 8))
        travel, deadlines = random_case(rng, n)
        problem = DeadlineTSPProblem(travel, np.concatenate([[rng.integers(0, 5)], deadlines]))
        instance = Instance("TimedTSP", None, PARK, 0.0, line_zones(n), deadlines=deadlines)
        orders = np.array([rng.permutation(n) for _ in range(8)])
        steps = entry_steps(travel, orders)
        rewarded, last = play(deadlines, orders, steps)
        ties += int(np.any(steps[..., None] == deadlines))
        partial += int(np.sum(rewarded < n))

        # The refinement's score: -(entries that count) * 1e6 + the step of the last of them.
        scores = score_orders(instance, orders, StepModel(travel))
        np.testing.assert_array_equal(-np.floor(scores / 1e6), rewarded)
        np.testing.assert_array_equal(scores + rewarded * 1e6, last)

        # The OR-Tools replay, on whole orders and on routes that leave zones out (they stay
        # unvisited, and their deadlines still end the episode).
        for order, played, at in zip(orders, rewarded, last, strict=True):
            route = order[: rng.integers(0, n + 1)]
            kept, arrivals = deadline_prefix(problem, (order + 1).tolist())
            assert len(kept) == played and (arrivals[-1] if arrivals else 0) == at
            kept, arrivals = deadline_prefix(problem, (route + 1).tolist())
            route_played, route_at = play(deadlines, route[None], entry_steps(travel, route[None]))
            assert len(kept) == route_played[0] and (arrivals[-1] if arrivals else 0) == route_at[0]
    assert ties > 100 and partial > 500  # the rule's edge cases really are exercised


def test_exact_deadline_plans_equal_brute_force_over_the_env_rules():
    rng = np.random.default_rng(7)
    for _ in range(60):
        n = int(rng.integers(1, 7))
        travel, deadlines = random_case(rng, n)
        plan = solve_deadline(DeadlineTSPProblem(travel, np.concatenate([[0], deadlines])))
        orders = np.array(list(itertools.permutations(range(n))))
        rewarded, last = play(deadlines, orders, entry_steps(travel, orders))
        best = rewarded.max()
        assert plan.visits == best
        assert plan.cost == (last[rewarded == best].min() if best else 0.0)
        # The plan's own order, played through the env's rules, earns what the plan claims.
        order = np.array(plan.zone_order, dtype=np.int64)
        played, at = play(deadlines, order[None], entry_steps(travel, order[None]))
        assert played[0] == plan.visits == len(order) and at[0] == plan.cost
