"""The command line, end to end (in-process, through ``cli.main``)."""

import csv
import json
import re
import sqlite3
from pathlib import Path

import pytest

from combrl import cli
from combrl.evaluation import BestKnownStore

DATA = Path(__file__).parent / "planners" / "data"


def test_plan_prints_known_optima_as_json(capsys):
    for name, optimum in [("burma14.tsp", 3323), ("ulysses16.tsp", 6859)]:
        assert cli.main(["plan", str(DATA / name), "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["cost"] == optimum and out["optimal"] is True and out["method"] == "exact"
        assert out["tour"][0] == out["tour"][-1] == 1  # TSPLIB numbering, closed from node 1
        assert sorted(out["tour"][:-1]) == list(range(1, len(out["tour"])))
        assert out["runtime_s"] >= 0


def test_plan_with_ortools_is_never_better_than_the_optimum(capsys):
    assert cli.main(["plan", str(DATA / "burma14.tsp"), "--method", "ortools", "--time-limit", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["cost"] >= 3323 and out["method"] == "ortools"


def test_plan_reports_malformed_files_with_the_line(tmp_path, capsys):
    bad = tmp_path / "bad.tsp"
    bad.write_text(
        "NAME : bad\nTYPE : TSP\nDIMENSION : 3\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n1 0 0\n2 3\n3 0 4\nEOF\n"
    )
    assert cli.main(["plan", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "line 7" in err and "bad.tsp" in err


def test_plan_unknown_file(capsys):
    assert cli.main(["plan", "/nonexistent/file.tsp"]) == 2
    assert "error" in capsys.readouterr().err


def test_solve_records_best_known_scores(tmp_path, capsys):
    store = tmp_path / "scores.sqlite"
    args = ["solve", "--task", "pointtsp", "--instances", "1000000-1000001", "--store", str(store)]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "PointTSP (2 maps" in out and "| mean return |" in out
    with sqlite3.connect(store) as db:
        rows = db.execute("SELECT instance_seed, best_return, upper_bound FROM best_known").fetchall()
    assert len(rows) == 2
    assert all(15 < best <= bound for _, best, bound in rows)
    # Solving again cannot lower a score: the second run sets no new best.
    assert cli.main(args) == 0
    assert "| 0 |" in capsys.readouterr().out


def test_solve_optimise_records_an_episode_that_replay_plays_again(tmp_path, capsys):
    store = tmp_path / "scores.sqlite"
    solve = ["solve", "--task", "timedtsp", "--instances", "1000036", "--store", str(store)]
    assert cli.main([*solve, "--optimise", "--budget", "3000", "--samples", "4"]) == 0
    out = capsys.readouterr().out
    assert "optimiser budget 3000 steps per map" in out and "| scripted return |" in out
    assert cli.main(["replay", "--task", "timedtsp", "--instance", "1000036", "--store", str(store)]) == 0
    out = capsys.readouterr().out
    assert "method scripted+mpc, replayed from its actions" in out and "success True" in out
    recorded, replayed = (float(x) for x in re.findall(r"(?:recorded|replayed) (\d+\.\d+)", out))
    assert recorded == replayed > 15


def test_solve_rejects_bad_seed_lists(capsys):
    assert cli.main(["solve", "--instances", "ten"]) == 2
    assert "bad seed list" in capsys.readouterr().err


def test_train_reports_bad_input(tmp_path, capsys):
    assert cli.main(["train", "--task", "snake", "--out", str(tmp_path)]) == 2
    assert "unknown task 'snake'" in capsys.readouterr().err
    assert cli.main(["train", "--resume", str(tmp_path / "nothing")]) == 2
    assert "no checkpoint" in capsys.readouterr().err


# --- one front door: every bad input takes one error path -------------------------------------


def _one_line_error(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"combrl {command}: error: " if command else "combrl: error: "), err
    return err


@pytest.fixture
def not_sqlite(tmp_path):
    path = tmp_path / "notes.sqlite"
    path.write_text("these are my notes, not a database\n" * 20)
    return path


@pytest.fixture
def foreign_checkpoint(tmp_path):
    path = tmp_path / "foreign.pt"
    path.write_bytes(b"PK\x03\x04 not a torch file")
    return path


BAD_INPUTS = [
    (["solve", "--instances", "ten"], "solve", "bad seed list 'ten'"),
    (["solve", "--instances", "5-"], "solve", "bad seed list '5-'"),
    (["solve", "--instances", "10-1"], "solve", "write the low seed first, e.g. '1-10'"),
    (["solve", "--instances", "3,3"], "solve", "list each map once"),
    (["solve", "--task", "snake"], "solve", "unknown task 'snake'; choose one of"),
    (["solve", "--optimise", "--budget", "0"], "solve", "--budget / --samples: budget must be an integer >= 1"),
    (["solve", "--budget", "5000"], "solve", "--budget set the optimiser: add --optimise to run it"),
    (["replay", "--instance", "5", "--store", "/no/such.sqlite"], "replay", "no best-known episode of PointTSP map 5"),
    (
        ["solve", "--method", "magic"],
        "solve",
        "'magic'",
    ),
    (["evaluate", "--policy", "scripted", "--task", "snake"], "evaluate", "unknown task 'snake'"),
    (["evaluate", "--policy", "scripted", "--episodes", "0"], "evaluate", "--episodes must be >= 1"),
    (["evaluate", "--policy", "scripted", "--episodes", "two"], "evaluate", "--episodes"),
    (["evaluate", "--policy", "no_such_module:factory", "--task", "pointtsp"], "evaluate", "cannot load policy"),
    (["evaluate", "--policy", "fancy", "--task", "pointtsp"], "evaluate", "unknown policy 'fancy'"),
    (["evaluate"], "evaluate", "--policy"),
    (["train", "--preset", "ppo-2"], "train", "unknown preset 'ppo-2'; choose one of ppo-0.99"),
    (["train", "--task", "snake"], "train", "unknown task 'snake'"),
    (["train", "--frames", "0"], "train", "frames must be >= 1"),
    (["train", "--gamma", "1.5"], "train", "gamma must be in (0, 1]"),
    (["train", "--resume", "/no/such/run"], "train", "no checkpoint"),
    (["train", "--no-such-flag", "1"], "train", "--no-such-flag"),
    (["report", "--store", "/no/such/store.sqlite"], "report", "no store at /no/such/store.sqlite: run 'combrl solve'"),
    (["plan", "/nonexistent/file.tsp"], "plan", "nonexistent"),
    (["plan", str(DATA / "burma14.tsp"), "--method", "annealing"], "plan", "'annealing'"),
    (["instance", "snake", "1"], "instance", "unknown task 'snake'"),
    (["render", "--task", "snake"], "render", "unknown task 'snake'"),
    (["frobnicate"], None, "unknown command 'frobnicate': choose one of solve, train"),
    ([], None, "missing command: choose one of solve, train"),
]


@pytest.mark.parametrize("argv, command, expected", BAD_INPUTS, ids=[" ".join(a[0]) or "nothing" for a in BAD_INPUTS])
def test_bad_input_is_one_line_naming_the_fix_and_exit_2(argv, command, expected, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing a failed command might write lands in the checkout
    assert cli.main(argv) == 2
    assert expected in _one_line_error(capsys, command)


def test_a_non_sqlite_store_and_a_foreign_checkpoint_are_refused(not_sqlite, foreign_checkpoint, capsys):
    for argv, command in [
        (["report", "--store", str(not_sqlite)], "report"),
        (
            [
                "evaluate",
                "--policy",
                "random",
                "--task",
                "pointtsp",
                "--instances",
                "1",
                "--episodes",
                "1",
                "--store",
                str(not_sqlite),
            ],
            "evaluate",
        ),
        (["solve", "--task", "colourmatch", "--instances", "1", "--store", str(not_sqlite)], "solve"),
        (["evaluate", "--policy", str(foreign_checkpoint), "--task", "pointtsp", "--instances", "1"], "evaluate"),
        (["train", "--resume", str(foreign_checkpoint)], "train"),
    ]:
        assert cli.main(argv) == 2, argv
        err = _one_line_error(capsys, command)
        assert str(not_sqlite if "notes" in err else foreign_checkpoint.parent) in err, err
    assert not_sqlite.read_text().startswith("these are my notes")  # and nothing was written into it


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("combrl ")


def _help_text(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 0
    # tyro draws boxes; keep the words
    return " ".join(capsys.readouterr().out.replace("│", " ").replace("╭", " ").split())


def test_train_help_lists_every_configuration_field_with_its_docstring(capsys):
    import ast
    import dataclasses
    import inspect
    import textwrap

    from combrl.rl import PPOConfig

    # The docstring under each field (the attribute-docstring convention tyro reads), from the source.
    body = ast.parse(textwrap.dedent(inspect.getsource(PPOConfig))).body[0].body
    docs = {
        a.target.id: b.value.value
        for a, b in zip(body, body[1:], strict=False)
        if isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
        and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant) and isinstance(b.value.value, str)
    }  # fmt: skip
    text = _help_text(capsys, ["train", "--help"])
    for field in dataclasses.fields(PPOConfig):
        flag = "--" + field.name.replace("_", "-")
        assert flag in text, flag
        doc = docs.get(field.name, "")
        assert doc, f"PPOConfig.{field.name} has no docstring"
        assert " ".join(doc.split()[:4]) in text, (field.name, doc)


def test_train_help_shows_the_chosen_presets_values(capsys):
    text = _help_text(capsys, ["train", "--preset", "ppo-vd-1", "--task", "colourmatch", "--help"])
    assert "(default: 0.005)" in text and "(default: 128000)" in text  # value coef, ColourMatch steps


def test_train_one_update_with_two_overridden_fields_records_them(tmp_path, capsys):
    out = tmp_path / "run"
    argv = [
        "train",
        "--preset",
        "ppo-1",
        "--task",
        "pointtsp",
        "--frames",
        "256",
        "--num-envs",
        "4",
        "--steps-per-update",
        "256",
        "--minibatch-size",
        "128",
        "--epochs",
        "1",
        "--entropy-coef",
        "0.01",
        "--hidden",
        "16",
        "--out",
        str(out),
    ]
    assert cli.main(argv) == 0
    assert "parameters" in capsys.readouterr().out
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["entropy_coef"] == 0.01 and config["config"]["hidden"] == 16
    assert config["config"]["gamma"] == 1.0 and config["preset"] == "ppo-1"  # the rest from the preset
    assert config["network"]["parameters"] > 0 and config["controller"] == "flat"
    # The same folder again: refused, naming both ways out, and the run is untouched.
    before = (out / "checkpoint.pt").read_bytes()
    assert cli.main(argv) == 2
    err = _one_line_error(capsys, "train")
    assert "--resume" in err and "--overwrite" in err
    assert (out / "checkpoint.pt").read_bytes() == before
    # --resume takes --eval-every: the next update also logs its return on one evaluation map.
    assert cli.main(["train", "--resume", str(out), "--frames", "512", "--eval-every", "1", "--eval-maps", "1"]) == 0
    with open(out / "progress.csv", newline="") as handle:
        logged = [row["eval_return_mean"] for row in csv.DictReader(handle)]
    assert logged[0] == "" and float(logged[1]) > -1e9
    assert cli.main(["train", "--resume", str(out), "--frames", "768", "--eval-maps", "0"]) == 2
    assert "eval_maps must be in 1" in _one_line_error(capsys, "train")


def test_importing_the_cli_loads_none_of_the_toolkit():
    # Each command imports what it uses, when it runs (`combrl --help` stays fast).
    import subprocess
    import sys

    code = (
        "import sys; from combrl import cli; "
        "assert not {'mujoco', 'combrl.envs', 'torch'} & set(sys.modules), sorted(sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_the_command_list_and_the_light_commands_help_load_neither_torch_nor_mujoco():
    # `combrl --help` lists train by its one line; only `combrl train` builds its flags from rl.
    import subprocess
    import sys

    for args in (["--help"], ["solve", "--help"], ["evaluate", "--help"], ["report", "--help"]):
        code = (
            "import contextlib, io, sys\nfrom combrl import cli\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            f"    try:\n        cli.main({args!r})\n    except SystemExit:\n        pass\n"
            "assert out.getvalue().startswith('usage: combrl'), out.getvalue()[:200]\n"
            "assert not {'torch', 'mujoco'} & set(sys.modules), sorted({'torch', 'mujoco'} & set(sys.modules))"
        )
        result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert result.returncode == 0, (args, result.stderr[-2000:])


def test_plan_ctrl_c_prints_the_best_tour_so_far_and_exits_130(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    import numpy as np

    xy = np.random.default_rng(0).uniform(0, 1000, (300, 2)).round()
    path = tmp_path / "big.tsp"
    path.write_text(
        "NAME : big\nTYPE : TSP\nDIMENSION : 300\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n"
        + "".join(f"{i + 1} {x:g} {y:g}\n" for i, (x, y) in enumerate(xy))
        + "EOF\n"
    )
    root = Path(__file__).parents[1]
    # SIGINT as at a terminal: a background job (CI's) starts with it ignored.
    # The child says when its imports are done, so that a loaded machine's slow start is not
    # mistaken for the solve.
    code = (
        "import signal, sys; from combrl import cli, planners; "
        "signal.signal(signal.SIGINT, signal.default_int_handler); "
        "print('imported', file=sys.stderr, flush=True); sys.exit(cli.main())"
    )
    argv = [sys.executable, "-c", code, "plan", str(path)]
    child = subprocess.Popen([*argv, "--method", "ortools", "--time-limit", "60", "--json"], cwd=root,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert child.stderr is not None and child.stderr.readline().strip() == "imported"
        time.sleep(5.0)  # reading and the first tours; its stall window is 12 s at 300 nodes
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=10)
    finally:
        child.kill()
    assert child.returncode == 130, err
    assert err.strip() == "combrl plan: interrupted; printed the best tour found so far"
    plan = json.loads(out)
    assert plan["interrupted"] is True and sorted(plan["tour"][:-1]) == list(range(1, 301))


def test_commands_other_than_train_parse_without_importing_torch():
    # Only train's flags come from rl's presets; `combrl plan` should not wait seconds for torch.
    import subprocess
    import sys

    code = (
        "import sys; from combrl import cli; parsed = cli._parse(['plan', 'x.tsp', '--method', 'ortools']); "
        "assert parsed.method == 'ortools' and 'torch' not in sys.modules, sorted(sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


@pytest.mark.slow  # ~25 s of trajectory optimisation; the retiming itself is tested in tests/planners/robot
def test_refine_retimes_a_scripted_best_and_replay_plays_it(tmp_path, capsys):
    """solve (the scripted episode: its plan, no actions) -> refine (drives the plan again, then
    retimes it: faster, method trajopt) -> replay."""
    store = tmp_path / "scores.sqlite"
    where = ["--instances", "5", "--store", str(store)]
    assert cli.main(["solve", "--task", "pointtsp", *where]) == 0
    capsys.readouterr()
    with BestKnownStore(store) as db:
        record = db.get("PointTSP", 5)
        assert record is not None and record.method == "scripted" and "actions" not in record.plan
    assert cli.main(["refine", "--task", "pointtsp", *where]) == 0
    row = capsys.readouterr().out.splitlines()[-3]  # the table's one row
    before, retimed, after = (float(x) for x in row.split("|")[1:4])
    assert after == retimed > before + 0.3  # measured: 25.21 -> 26.36 (the plan driven again, then retimed)
    assert cli.main(["replay", "--task", "pointtsp", "--instance", "5", "--store", str(store)]) == 0
    out = capsys.readouterr().out
    assert "method trajopt, replayed from its actions" in out and f"recorded {after:.6f}, replayed {after:.6f}" in out


def test_refine_refuses_colourmatch_and_a_margin_outside_the_zone(tmp_path, capsys):
    store = ["--store", str(tmp_path / "s.sqlite")]
    assert cli.main(["refine", "--task", "colourmatch", *store]) == 2
    assert "cooldowns" in capsys.readouterr().err
    assert cli.main(["refine", "--margin", "0.25", *store]) == 2
    assert "margin" in capsys.readouterr().err


def test_grid_set_reads_each_value_as_train_reads_its_flag():
    """One parser: ``combrl grid --set FIELD=VALUE`` gives the value ``combrl train --field VALUE`` does."""
    items = ["hidden=128", "network=small", "stagger_starts=false", "init=pytorch", "entropy_coef=1e-3"]
    flags = [
        "--hidden",
        "128",
        "--network",
        "small",
        "--no-stagger-starts",
        "--init",
        "pytorch",
        "--entropy-coef",
        "1e-3",
    ]
    train = cli._parse(["train", *flags]).config
    assert cli.parse_overrides(items) == tuple(
        sorted((k.split("=")[0], getattr(train, k.split("=")[0])) for k in items)
    )
    assert dict(cli.parse_overrides(["hidden=None"])) == {"hidden": None}  # as --hidden None
    for bad in ("hidden=3.5", "network=big", "stagger_starts=maybe", "nope=1"):
        with pytest.raises(ValueError, match="bad override"):
            cli.parse_overrides([bad])
