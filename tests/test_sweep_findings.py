"""Findings of issue 26's sweep (commands tried as a user would), each reproduced first, then fixed:
bad input gets one clear line, nothing is written, and nothing is silently wrong."""

import logging
import time

import pytest

from combrl import cli, envs
from combrl.evaluation import BestKnownStore
from combrl.evaluation.runner import evaluate
from combrl.evaluation.store import StoreError
from combrl.planners import read_tsplib
from combrl.planners.robot.optimise import decode_actions
from combrl.rl import PPOConfig
from combrl.rl.config import ConfigError


def _one_line_error(capsys, command: str, text: str) -> None:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"combrl {command}: error:") and text in err, err


def test_the_library_store_refuses_a_return_above_the_stored_bound(tmp_path):
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        store.set_upper_bound("PointTSP", 1_000_000, 29.16)
        with pytest.raises(StoreError, match="exceeds the certified upper bound 29.16"):
            store.offer("PointTSP", 1_000_000, 35.0, method="mine", version="1")
        assert store.get("PointTSP", 1_000_000).best_return is None  # nothing recorded
        assert store.offer("PointTSP", 1_000_000, 25.0, method="mine", version="1")
        with pytest.raises(StoreError):  # one bad record in a batch: none of it is written
            store.offer_many(
                [
                    {"task": "PointTSP", "instance_seed": 7, "value": 20.0, "method": "m", "version": "1"},
                    {"task": "PointTSP", "instance_seed": 1_000_000, "value": 30.0, "method": "m", "version": "1"},
                ]
            )
        assert store.get("PointTSP", 7) is None


@pytest.mark.parametrize("command", ["solve", "evaluate", "refine"])
def test_a_seed_range_past_the_seeds_that_exist_is_refused_before_it_expands(tmp_path, capsys, command):
    began = time.perf_counter()
    policy = ["--policy", "scripted"] if command == "evaluate" else []
    code = cli.main([command, *policy, "--instances", "0-999999999999", "--store", str(tmp_path / "s.sqlite")])
    assert code == 2 and time.perf_counter() - began < 5
    _one_line_error(capsys, command, "seeds are 0 … 4294967294")
    assert cli.main(["grid", "--seeds", "0-4294967295000", "--out", str(tmp_path / "g")]) == 2
    capsys.readouterr()
    assert not (tmp_path / "s.sqlite").exists() and not (tmp_path / "g").exists()


def test_the_largest_instance_seed_is_named_right():
    envs.make_instance("PointTSP", 4_294_967_294)  # the last map that exists
    with pytest.raises(envs.InstanceError, match="0 … 4294967294, got 4294967295"):
        envs.make_instance("PointTSP", 4_294_967_295)
    with pytest.raises(cli.UsageError, match="too many|more than"):
        cli.parse_seeds("0-4294967294")


def test_evaluate_checks_its_seed_and_size_before_it_plays(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"seed must be an integer in 0 … 9223372036854775807"):
        evaluate("random", "PointTSP", seed=2**63)
    with pytest.raises(ValueError, match="more than the 100,000"):
        evaluate("random", "PointTSP", episodes=10_000_000)
    store = tmp_path / "s.sqlite"
    assert cli.main(["evaluate", "--policy", "random", "--seed", str(2**63), "--store", str(store)]) == 2
    _one_line_error(capsys, "evaluate", "seed must be an integer")


FLAGS = ["--learning-rate inf", "--entropy-coef nan", "--value-coef nan", "--init-log-std nan"]


@pytest.mark.parametrize("flag", FLAGS)
def test_non_finite_training_flags_are_refused_before_a_folder_is_made(tmp_path, capsys, flag):
    out = tmp_path / "run"
    assert cli.main(["train", "--out", str(out), "--frames", "100", *flag.split()]) == 2
    _one_line_error(capsys, "train", "must be a finite number")
    assert not out.exists()
    with pytest.raises(ConfigError, match="learning_rate must be a finite number"):
        PPOConfig(learning_rate=float("inf"))


def test_plan_files_a_symmetric_type_must_have_and_geo_minutes(tmp_path):
    asym = tmp_path / "asym.tsp"
    asym.write_text(
        "TYPE: TSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: FULL_MATRIX\n"
        "EDGE_WEIGHT_SECTION\n0 1 2\n5 0 1\n2 1 0\nEOF\n"
    )
    with pytest.raises(ValueError, match=r"d\(1,2\) = 1 and d\(2,1\) = 5: declare TYPE ATSP"):
        read_tsplib(asym)
    geo = tmp_path / "geo.tsp"
    geo.write_text(
        "TYPE: TSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: GEO\nNODE_COORD_SECTION\n1 16.47 96.10\n2 16.47 94.75\n"
        "3 20.09 92.54\nEOF\n"
    )
    with pytest.raises(ValueError, match=r"line 6.*94.75 of node 2 has 75 minutes"):
        read_tsplib(geo)


def test_a_stored_plan_whose_actions_are_not_encoded_breaks_nothing(tmp_path, capsys):
    for bad in (12, ["x"], "not base64!", "aGVsbG8="):
        with pytest.raises(ValueError, match="encoded actions"):
            decode_actions(bad)  # type: ignore[arg-type]
    store = tmp_path / "s.sqlite"
    with BestKnownStore(store) as db:
        db.offer("PointTSP", 5, 20.0, method="mine", version="1", plan={"order": [1, 2], "actions": 12})
    assert cli.main(["replay", "--task", "pointtsp", "--instance", "5", "--store", str(store)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "encoded actions" in err, err
    assert cli.main(["refine", "--task", "pointtsp", "--instances", "5", "--store", str(store)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot be retimed" in err, err


TINY_RUN = ["--frames", "400", "--num-envs", "4", "--steps-per-update", "400", "--minibatch-size", "200"]
TINY_RUN += ["--epochs", "1", "--network", "small"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A finished one-update run folder (its checkpoint is what the tests below damage or evaluate)."""
    out = tmp_path_factory.mktemp("tiny") / "run"
    assert cli.main(["train", "--out", str(out), *TINY_RUN]) == 0
    return out


@pytest.mark.parametrize(
    "bad",
    [["--device", "cuda"], ["--preset", "fixed-skills", "--skill-length", "300", "--time-limit", "200"]],
    ids=["cuda-on-cpu", "skill-longer-than-episode"],
)
def test_overwrite_deletes_nothing_when_the_new_run_is_refused(tiny_run, tmp_path, capsys, bad):
    import shutil

    import torch

    if bad[0] == "--device" and torch.cuda.is_available():
        pytest.skip("this machine has CUDA: --device cuda is not an error here")
    out = tmp_path / "run"
    shutil.copytree(tiny_run, out)
    before = (out / "checkpoint.pt").read_bytes()
    assert cli.main(["train", "--out", str(out), *TINY_RUN, "--overwrite", *bad]) == 2
    capsys.readouterr()
    assert (out / "checkpoint.pt").read_bytes() == before and (out / "progress.csv").exists()


def test_one_run_owns_its_folder(tmp_path):
    from combrl.rl.training import RunFolderError, _run_folder_lock, train

    out = tmp_path / "run"
    with _run_folder_lock(out):  # another process's run, as far as the lock can tell
        with pytest.raises(RunFolderError, match="another process is training in"):
            train("PointTSP", "ppo-0.99", frames=400, out=out)
    assert not (out / "config.json").exists() and not (out / "checkpoint.pt").exists()


def test_a_damaged_checkpoint_is_refused(tiny_run, tmp_path, capsys):
    import torch

    from combrl.rl.checkpoint import CheckpointError, load_checkpoint

    raw = bytearray((tiny_run / "checkpoint.pt").read_bytes())
    data = torch.load(tiny_run / "checkpoint.pt", weights_only=True)
    weights = max((t for t in data["model"].values() if isinstance(t, torch.Tensor)), key=lambda t: t.numel())
    at = raw.find(weights.numpy().tobytes()[:64])  # torch stores tensors uncompressed: the bytes are there
    assert at > 0
    for i in range(at, at + 200):
        raw[i] ^= 0xFF  # 200 bytes inverted, inside the weights (torch does not check its zip's CRCs)
    damaged = tmp_path / "checkpoint.pt"
    damaged.write_bytes(raw)
    with pytest.raises(CheckpointError, match="damaged"):
        load_checkpoint(damaged)
    assert cli.main(["evaluate", "--policy", str(damaged), "--store", str(tmp_path / "s.sqlite")]) == 2
    _one_line_error(capsys, "evaluate", "damaged")


def test_evaluations_of_two_checkpoints_never_replace_each_other(tiny_run, tmp_path, capsys):
    other = tmp_path / "other"
    assert cli.main(["train", "--out", str(other), *TINY_RUN, "--seed", "1"]) == 0
    store = tmp_path / "s.sqlite"
    quick = ["--task", "pointtsp", "--instances", "1000000", "--episodes", "1", "--store", str(store)]
    assert cli.main(["evaluate", "--policy", str(tiny_run), *quick]) == 0
    capsys.readouterr()
    assert cli.main(["evaluate", "--policy", str(tiny_run), *quick]) == 0  # the same one again: replaces
    assert "recorded before" in capsys.readouterr().out
    assert cli.main(["evaluate", "--policy", str(other), *quick]) == 2  # ppo-0.99@400 too, another policy
    _one_line_error(capsys, "evaluate", "from another policy")
    with BestKnownStore(store) as db:
        [row] = db.episodes()
    assert row.policy_id.startswith(str(tiny_run) + "@sha256:")


def test_flags_given_with_resume_are_refused_not_ignored(tiny_run, capsys):
    before = (tiny_run / "checkpoint.pt").read_bytes()
    assert cli.main(["train", "--resume", str(tiny_run), "--frames", "800", "--seed", "3", "--epochs=2"]) == 2
    _one_line_error(capsys, "train", "--epochs, --seed would be ignored")
    assert (tiny_run / "checkpoint.pt").read_bytes() == before


def test_a_failing_grid_trial_is_one_plain_line_not_rays_coloured_traceback():
    """What Tune logs for a failed attempt, and what the grid's summary shows, name the trial's own
    error without the worker's title, colour codes or traceback."""
    ray_exceptions = pytest.importorskip("ray.exceptions")
    from combrl.evaluation.grid import _OneLineTrialErrors, error_line

    error = ray_exceptions.RayTaskError(
        "_trial", "Traceback (most recent call last):\n  File ...\nValueError: bad", ValueError("bad steps"),
        proctitle="ray::_trial()", pid=4321, ip="10.0.0.7",
    )  # fmt: skip
    assert "\x1b[" in str(error) and "pid=4321" in str(error)  # what was printed before
    assert error_line(error) == "ValueError: bad steps"
    logger = logging.getLogger("ray.tune.execution.tune_controller")
    kept: list[logging.LogRecord] = []

    class Keep(logging.Handler):  # Ray's loggers do not propagate to pytest's root handler
        def emit(self, record: logging.LogRecord) -> None:
            kept.append(record)

    one_line, keep = _OneLineTrialErrors(), Keep()
    logger.addFilter(one_line)
    logger.addHandler(keep)
    try:
        logger.error("Trial task failed for trial %s", "PointTSP_ppo-0.99_seed0", exc_info=error)
    finally:
        logger.removeFilter(one_line)
        logger.removeHandler(keep)
    [record] = kept
    text = logging.Formatter().format(record)
    assert text == "Trial task failed for trial PointTSP_ppo-0.99_seed0: ValueError: bad steps"
    assert record.exc_info is None
