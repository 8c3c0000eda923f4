"""The inertial bound: each ingredient against the MuJoCo model, the certificate's closed forms
against a direct simulation of the relaxed dynamics, the programme over orders against brute
force, and the whole against real episodes (the shipped best-known ones: the fastest we have)."""

import itertools
import math

import mujoco
import numpy as np
import pytest

from combrl import envs
from combrl.envs import rules
from combrl.envs.world import SUBSTEPS, load_model_xml
from combrl.evaluation.references import shipped_references
from combrl.planners.robot import bound
from combrl.planners.robot.optimise import decode_actions
from combrl.planners.robot.tasks import straight_line_bound


def _com_trajectories(trials: int, steps: int, seed: int = 0):
    """Substep-by-substep centre of mass, body origin and yaw rate under random, bang-bang,
    sinusoidal and square-wave controls (the kinds that make the yaw servo chatter)."""
    model = mujoco.MjModel.from_xml_string(load_model_xml())
    data = mujoco.MjData(model)
    body = model.body("robot").id
    yaw = model.jnt_qposadr[model.joint("z").id]
    rng = np.random.default_rng(seed)
    for trial in range(trials):
        mujoco.mj_resetData(model, data)
        data.qpos[yaw] = rng.uniform(0, 2 * math.pi)
        mujoco.mj_forward(model, data)
        com, origin, rate = [data.xipos[body, :2].copy()], [data.xpos[body, :2].copy()], [0.0]
        for k in range(steps):
            kind = trial % 5
            if kind == 0:
                ctrl = rng.uniform(-1, 1, 2)
            elif kind == 1:
                ctrl = np.array([1.0, rng.choice([-1.0, 1.0])])
            elif kind == 2:
                ctrl = np.array([rng.choice([-1.0, 1.0]), rng.uniform(-1, 1)])
            elif kind == 3:
                ctrl = np.array([1.0, math.sin(k / 20)])
            else:
                ctrl = np.array([np.sign(math.sin(k / 37)), 0.5 * np.sign(math.sin(k / 7))])
            data.ctrl[:] = ctrl
            for _ in range(SUBSTEPS):
                mujoco.mj_step(model, data)
                mujoco.mj_kinematics(model, data)
                com.append(data.xipos[body, :2].copy())
                origin.append(data.xpos[body, :2].copy())
                rate.append(float(data.qvel[2]))
        yield np.array(com), np.array(origin), np.array(rate)


def test_centre_of_mass_envelope_holds_on_the_mujoco_model():
    h = envs.world.PointWorld(1).model.opt.timestep
    worst_accel = worst_speed = worst_offset = worst_rate = 0.0
    for com, origin, rate in _com_trajectories(trials=30, steps=1000):
        velocity = np.diff(com, axis=0) / h  # ṽ_n: exact for the positions, by definition
        velocity = np.vstack([np.zeros((1, 2)), velocity])  # at rest before the first substep
        residual = (velocity[1:] - bound.DECAY * velocity[:-1]) / h
        worst_accel = max(worst_accel, np.linalg.norm(residual, axis=1).max())
        worst_speed = max(worst_speed, np.linalg.norm(velocity, axis=1).max())
        worst_offset = max(worst_offset, np.linalg.norm(com - origin, axis=1).max())
        worst_rate = max(worst_rate, np.abs(rate).max())
    assert worst_accel <= bound.ACCEL
    assert worst_speed <= bound.SPEED
    assert worst_offset <= bound.COM_OFFSET
    assert worst_rate <= 3.1  # the yaw-rate figure in ACCEL's derivation
    # and the envelope is not slack: the thrust really reaches ~2.9 m/s² and ~1.5 m/s
    assert worst_accel > 2.85 and worst_speed > 1.45


def test_decay_is_the_implicit_damping_of_mujocos_euler():
    model = mujoco.MjModel.from_xml_string(load_model_xml())
    data = mujoco.MjData(model)
    data.qvel[0] = 1.0
    mujoco.mj_step(model, data)
    assert data.qvel[0] == pytest.approx(bound.DECAY, abs=1e-8)


def _relaxed_position(n_total: int, entry_velocity: np.ndarray, thrust: np.ndarray) -> np.ndarray:
    """Positions of the relaxed model stepped literally: ṽ' = a ṽ + h u, p' = p + h ṽ'."""
    h, a = envs.world.PointWorld(1).model.opt.timestep, bound.DECAY
    p, v = np.zeros(2), entry_velocity.astype(float)
    out = [p.copy()]
    for m in range(n_total):
        v = a * v + h * thrust[m]
        p = p + h * v
        out.append(p.copy())
    return np.array(out)


def _attained(l1: float, l2: float, chi: float, t1: int, t2: int) -> float:
    """The largest λ1 f1·(p(N1) - p(0)) + λ2 f2·(p(N) - p(N1)) of the relaxed model, attained by
    u_m = ACCEL·g_m/|g_m| and the entry velocity SPEED along its coefficient, both built from
    impulse responses of the literal recursion."""
    n1, n = bound.SUBSTEPS * t1, bound.SUBSTEPS * (t1 + t2)
    f1, f2 = np.array([1.0, 0.0]), np.array([math.cos(chi), math.sin(chi)])

    def objective(path: np.ndarray) -> float:
        return l1 * f1 @ (path[n1] - path[0]) + l2 * f2 @ (path[n] - path[n1])

    zero = np.zeros((n, 2))
    kernel = np.zeros((n, 2))
    for m in range(n):  # the response to a unit impulse along each axis at substep m
        for axis in range(2):
            thrust = zero.copy()
            thrust[m, axis] = 1.0
            kernel[m, axis] = objective(_relaxed_position(n, np.zeros(2), thrust))
    w_coeff = np.array([objective(_relaxed_position(n, e, zero)) for e in np.eye(2)])
    best_thrust = bound.ACCEL * kernel / np.linalg.norm(kernel, axis=1, keepdims=True)
    best_velocity = bound.SPEED * w_coeff / np.linalg.norm(w_coeff)
    return objective(_relaxed_position(n, best_velocity, best_thrust))


def test_dynamics_table_is_the_support_function_of_the_relaxed_model():
    # The table's closed forms say: over every control and entry velocity, the certificate's left
    # side is at most table - radii. Compare with the maximiser built by brute force.
    l1, l2, chi = bound._grid()
    table = bound._dynamics_terms(False)
    rng = np.random.default_rng(3)
    for _ in range(3):
        f, t1, t2 = int(rng.integers(len(l1))), int(rng.integers(1, 30)), int(rng.integers(1, 30))
        middle = math.sqrt(max(l1[f] ** 2 + l2[f] ** 2 - 2 * l1[f] * l2[f] * math.cos(chi[f]), 0))
        radii = bound._RADIUS * (l1[f] + l2[f] + middle)
        assert _attained(l1[f], l2[f], chi[f], t1, t2) == pytest.approx(table[t1, t2, f] - radii, rel=1e-9)


def _tiny_instance(seed: int, n: int, task: str = "PointTSP") -> envs.Instance:
    rng = np.random.default_rng(seed)
    base = envs.make_instance(task, 1_000_000 + seed)
    zones = base.zones[rng.permutation(len(base.zones))[:n]]
    extra = {}
    if task == "TimedTSP":
        extra["deadlines"] = tuple(int(d) for d in rng.integers(60, 400, n))
    if task == "ColourMatch":
        extra["colours"] = tuple(int(c) for c in rng.integers(0, 3, n))
    return envs.Instance(task, None, base.robot_xy, base.robot_yaw, zones, **extra)


def _order_recursion(legs, excess, order):
    """Lower bounds (t_1 .. t_K) of one zone order, the programme's recursion on one path."""
    c, y, f, prev, last = legs[0, order[0]], 0.0, legs[0, order[0]], 0, order[0]
    times = [c]
    for k in order[1:]:
        step = legs[last, k]
        triple = legs[prev, last] + step + excess[prev, last, k]
        c, y, f = bound._extend(np.float64(c), np.float64(y), np.float64(f), step, triple)
        times.append(float(c))
        prev, last = last, k
    return times


@pytest.mark.parametrize("seed", range(3))
def test_programme_never_exceeds_the_best_order_and_beats_the_straight_line(seed):
    inst = _tiny_instance(seed, 6)
    legs = bound.single_legs(inst)
    excess = bound.triple_excess(inst, legs)
    orders = itertools.permutations(range(1, 7))
    brute = min(_order_recursion(legs, excess, list(order))[-1] for order in orders)
    got = bound.inertial_bound(inst)
    # The programme keeps the minimum of each bound over the paths into a state: a relaxation of
    # the best single order, never above it (that would be unsound), and here never below the
    # straight-line optimum.
    assert got.last_entry <= brute
    straight, plan = straight_line_bound(inst)
    assert got.last_entry >= math.ceil(plan.cost - 1e-9)
    assert got.value <= straight


def test_timed_programme_counts_like_brute_force():
    inst = _tiny_instance(5, 6, "TimedTSP")
    legs = bound.single_legs(inst)
    excess = bound.triple_excess(inst, legs)
    due = np.asarray(inst.deadlines)
    best = 0
    for order in itertools.permutations(range(6)):
        times = _order_recursion(legs, excess, [z + 1 for z in order])
        best = max(best, int(rules.counted_entries(times, due[list(order)])))
    assert bound.inertial_bound(inst).visits >= best  # a relaxation may count more, never fewer


def test_turning_costs_time_and_straight_runs_do_not():
    inst = envs.make_instance("PointTSP", 1_000_000)
    legs = bound.single_legs(inst)
    excess = bound.triple_excess(inst, legs)
    xy = np.vstack([inst.robot_xy, inst.zones])
    i, j, k = np.meshgrid(*[np.arange(1, 16)] * 3, indexing="ij")
    # Legs within the certificate's table (longer ones keep their single-leg bounds).
    valid = (i != j) & (j != k) & (i != k) & (legs[i, j] <= 100) & (legs[j, k] <= 100)
    d1, d2 = xy[j] - xy[i], xy[k] - xy[j]
    cos_turn = np.sum(d1 * d2, axis=-1) / (np.linalg.norm(d1, axis=-1) * np.linalg.norm(d2, axis=-1) + 1e-12)
    sharp, gentle = valid & (cos_turn < -0.9), valid & (cos_turn > 0.9)
    straight = excess[i[gentle], j[gentle], k[gentle]]
    u_turn = excess[i[sharp], j[sharp], k[sharp]]
    # Going straight through a zone still crosses it: the single-leg bounds both cut its radius
    # (0.4 m, 13 steps at top speed, would be counted twice). A U-turn costs far more.
    assert straight.max() <= 14
    assert np.median(u_turn) >= np.median(straight) + 10


def _entries(instance: envs.Instance, actions: np.ndarray) -> tuple[list[tuple[int, int]], float, bool]:
    """(step, zone) of every zone that changed state, the return and success, replayed in the
    world with the env's own rules."""
    world = envs.PointWorld(1)
    state = world.initial_state([instance])
    task = rules.initial_state([instance])
    entries, total, success = [], 0.0, False
    for action in np.asarray(actions, dtype=np.float32):
        state = world.step(state, np.clip(action, -1, 1)[None].astype(np.float64))
        task, outcome = rules.step(task, world.robot_xy(state))
        total += float(outcome.reward[0])
        if outcome.entered[0] >= 0:
            entries.append((int(task.t[0]), int(outcome.entered[0])))
        if outcome.terminated[0] or outcome.truncated[0]:
            success = bool(outcome.is_success[0])
            break
    world.close()
    return entries, total, success


def _check_episode(record: dict, excess: np.ndarray, legs: np.ndarray, inertial: bound.InertialBound | None):
    instance = envs.make_instance(record["task"], record["instance_seed"])
    entries, total, success = _entries(instance, decode_actions(record["plan"]["actions"]))
    assert total == pytest.approx(record["best_return"], abs=1e-9)  # the replay is the episode
    nodes = [0] + [z + 1 for _, z in entries]
    times = [0] + [t for t, _ in entries]
    for m in range(1, len(nodes)):
        assert times[m] - times[m - 1] >= legs[nodes[m - 1], nodes[m]] or nodes[m] == nodes[m - 1]
    for m in range(2, len(nodes)):
        i, j, k = nodes[m - 2], nodes[m - 1], nodes[m]
        if i != j and j != k:
            assert times[m] - times[m - 2] >= legs[i, j] + legs[j, k] + excess[i, j, k], (instance.seed, m)
    if inertial is not None:
        assert record["best_return"] <= inertial.value + 1e-9
        if success:
            assert times[-1] >= inertial.last_entry


def _shipped(task: str) -> list[dict]:
    return [r for r in shipped_references() if r["task"] == task and r["plan"] and r["plan"].get("actions")]


@pytest.mark.slow
@pytest.mark.shipped_references
@pytest.mark.parametrize("task", list(envs.TASKS))
def test_fastest_known_episodes_respect_every_two_leg_bound(task):
    records = _shipped(task)[:2]
    assert records, "the shipped table has optimised episodes"
    for record in records:
        instance = envs.make_instance(task, record["instance_seed"])
        legs = bound.single_legs(instance)
        _check_episode(record, bound.triple_excess(instance, legs), legs, bound.inertial_bound(instance))


@pytest.mark.slow
@pytest.mark.shipped_references
@pytest.mark.parametrize("task", list(envs.TASKS))
def test_every_shipped_episode_respects_the_inertial_bound(task):
    for record in _shipped(task):
        instance = envs.make_instance(task, record["instance_seed"])
        legs = bound.single_legs(instance)
        _check_episode(record, bound.triple_excess(instance, legs), legs, bound.inertial_bound(instance))
