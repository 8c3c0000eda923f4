"""The runner and the report, end to end on a few maps, with the real store and real figures."""

import json

import matplotlib.image
import numpy as np
import pytest

from combrl import cli, envs
from combrl.evaluation import runner
from combrl.evaluation.report import ReportError, collect_scores, summarise, write_report
from combrl.evaluation.runner import PolicyError, evaluate
from combrl.evaluation.store import BestKnownStore

SEEDS = [1_000_000, 1_000_001, 1_000_002]


def constant_policy(env):
    """A module:callable policy for the runner: full thrust, gentle left turn."""
    return lambda obs, env: np.tile([1.0, 0.3], (env.num_envs, 1))


def test_scripted_and_random_recorded_and_normalised(tmp_path):
    with BestKnownStore(tmp_path / "s.sqlite") as store:
        scripted = evaluate("scripted", "PointTSP", seeds=SEEDS, episodes=2, store=store)
        rand = evaluate("random", "PointTSP", seeds=SEEDS, episodes=2, seed=1, store=store)
        assert scripted.returns.shape == (3, 2) and scripted.success.all()
        assert scripted.new_best == 3  # one per map: the identical second episode ties
        assert rand.new_best == 0 and rand.returns.max() < 15
        rows = store.episodes(task="PointTSP")
        assert len(rows) == 12
        first = next(r for r in rows if r.method == "scripted")
        assert len(first.entries) == 15 and first.entries == tuple(sorted(first.entries))
        assert first.length == first.entries[-1] and first.set_best
        assert first.return_099 < first.episode_return
        tables = {t.method: t for t in collect_scores(store)}
        summary = summarise(tables["random"], store, n_boot=200)
        assert 0 <= summary["normalised_mean"] < 0.2
        best = summarise(tables["scripted"], store, n_boot=200)
        assert best["normalised_mean"] == pytest.approx(1.0)
        lo, hi = best["normalised_iqm_ci"]
        assert lo <= best["normalised_iqm"] <= hi


def test_same_seed_same_numbers_and_callable_policies():
    a = evaluate("random", "ColourMatch", seeds=SEEDS, episodes=2, seed=4)
    b = evaluate("random", "ColourMatch", seeds=SEEDS, episodes=2, seed=4)
    assert np.array_equal(a.returns, b.returns) and np.array_equal(a.lengths, b.lengths)
    c = evaluate("tests.evaluation.test_runner:constant_policy", "PointTSP", seeds=SEEDS, episodes=1)
    assert c.method == "tests.evaluation.test_runner:constant_policy" and c.returns.shape == (3, 1)


def test_bad_policies_and_empty_store(tmp_path):
    with pytest.raises(PolicyError, match="unknown policy 'nonsense'"):
        evaluate("nonsense", "PointTSP", seeds=SEEDS)
    with pytest.raises(PolicyError, match="cannot load policy"):
        evaluate("no_such_module:make", "PointTSP", seeds=SEEDS)
    checkpoint = tmp_path / "policy.pt"
    checkpoint.write_bytes(b"not a checkpoint")
    with pytest.raises(PolicyError, match="not a readable checkpoint"):
        evaluate(str(checkpoint), "PointTSP", seeds=SEEDS)
    with BestKnownStore(tmp_path / "empty.sqlite") as store:
        with pytest.raises(ReportError, match="no evaluation episodes"):
            write_report(store, tmp_path / "report")


def test_report_writes_tables_and_figures(tmp_path, monkeypatch):
    store_path = tmp_path / "s.sqlite"
    assert (
        cli.main(["solve", "--task", "colourmatch", "--instances", "1000000-1000002", "--store", str(store_path)]) == 0
    )
    for policy in ("scripted", "random"):
        assert (
            cli.main(
                [
                    "evaluate",
                    "--policy",
                    policy,
                    "--task",
                    "colourmatch",
                    "--episodes",
                    "2",
                    "--instances",
                    "1000000-1000002",
                    "--store",
                    str(store_path),
                ]
            )
            == 0
        )
    out = tmp_path / "report"
    # --runs names its folder (training runs lying around the checkout must not count): one run in it
    # logged its return on the evaluation maps beside its training return.
    (tmp_path / "runs" / "ppo").mkdir(parents=True)
    (tmp_path / "runs" / "ppo" / "progress.csv").write_text(
        "frames,episode_return_mean,eval_return_mean\n100,1.0,\n200,2.0,5.0\n300,3.0,\n400,4.0,7.5\n"
    )

    # The report reads the store and runs nothing: no env is built and no policy loaded.
    def refuse(*args, **kwargs):
        raise AssertionError("the report ran an env or a policy")

    monkeypatch.setattr(envs.TaskVectorEnv, "__init__", refuse)
    monkeypatch.setattr(runner, "policy_factory", refuse)
    assert cli.main(["report", "--store", str(store_path), "--out", str(out), "--runs", str(tmp_path / "runs")]) == 0
    index = (out / "index.md").read_text()
    # What the evaluations recorded: both methods' paths on the first map, and the random policy's
    # rewards, two episodes from each of the three maps, for the variance of the return.
    assert "ColourMatch: trajectories on map 1000000 (each method's first episode there" in index
    assert "(the random policy: over the episodes from each map's start, averaged over 3 maps; 6 episodes)" in index
    with BestKnownStore(store_path) as store:
        traces = store.traces("ColourMatch")
    assert len(traces) == 12 and all(t.rewards is not None and len(t.rewards) == t.length for t in traces)
    assert sorted((t.method, t.episode) for t in traces if t.path is not None) == [
        ("random", 0), ("random", 1), ("scripted", 0), ("scripted", 1)]  # fmt: skip
    assert "episodes set a new best-known score" in index and "| scripted | ColourMatch |" in index
    rows = json.loads((out / "results.json").read_text())
    scripted = next(r for r in rows if r["method"] == "scripted")
    assert 0 < scripted["fraction_of_bound"] <= 1
    assert scripted["new_best"] == 0  # solve had already recorded these scores
    figures = sorted((out / "figures").glob("*.png"))
    assert len(figures) == 8  # the aggregate metrics and the performance profile, and the run's two curves
    # Where runs logged evaluation-map returns, those curves come first.
    assert index.index("Learning curves on the evaluation maps") < index.index("Learning curves: training return")
    for figure in figures:
        image = matplotlib.image.imread(figure)
        assert image.shape[0] > 200 and image.shape[1] > 200
        assert len(np.unique(image.reshape(-1, image.shape[-1]).round(2), axis=0)) > 5
        assert figure.name in index
    # Beside the paper's reported means, each labelled as one, in the order of their scores;
    # they are no runs of the store: no best-known score moved and no row of theirs was stored.
    section = index[index.index("**Beside reference scores**") :]
    assert "| Zone-goals (zone-goals) | 18.95 | paper (reported mean, 150 M frames) |" in section
    assert "| scripted | " in section and "this store (1 seeds × 3 maps × 2 episodes)" in section
    table = [line for line in section.split("*ColourMatch*")[1].splitlines() if line.count("|") == 4][2:]
    means = [float(line.split("|")[2]) for line in table]
    assert means == sorted(means, reverse=True)
    with BestKnownStore(store_path) as store:
        assert {r.method for r in store.episodes()} == {"scripted", "random"}
    assert cli.main(["report", "--store", str(store_path), "--out", str(out), "--compare", "none",
                            "--runs", str(tmp_path / "runs")]) == 0  # fmt: skip
    assert "Beside reference scores" not in (out / "index.md").read_text()
    check_booktabs((out / "results.tex").read_text(), tables=4, rows=len(rows))
    for png in figures:  # every figure also as a vector file beside it
        assert png.with_suffix(".pdf").read_bytes().startswith(b"%PDF-") and png.with_suffix(".svg").exists()


def check_booktabs(tex: str, *, tables: int, rows: int) -> None:
    """No TeX engine installs from the package registries here, so the LaTeX is checked as text:
    balanced tabulars and braces, the booktabs rules in order, every row as wide as its header,
    and no unescaped special character in a cell."""
    import re

    assert tex.count(r"\begin{tabular}") == tex.count(r"\end{tabular}") == tables
    depth = 0
    for i, c in enumerate(tex):
        if c in "{}" and (i == 0 or tex[i - 1] != "\\"):
            depth += 1 if c == "{" else -1
            assert depth >= 0
    assert depth == 0
    for block in tex.split(r"\begin{tabular}")[1:]:
        body = block.split(r"\end{tabular}")[0]
        lines = [line for line in body.splitlines() if line.endswith(r"\\")]
        assert body.index(r"\toprule") < body.index(r"\midrule") < body.index(r"\bottomrule")
        widths = {len(re.split(r"(?<!\\)&", line)) for line in lines}
        assert len(widths) == 1, widths  # every row as wide as the header
        assert not re.search(r"(?<!\\)[%#_$]", body)
    assert len([line for line in tex.split("% Every figure")[1].splitlines() if line.endswith(r"\\")]) == rows + 1


def test_report_cli_errors(tmp_path, capsys):
    assert cli.main(["report", "--store", str(tmp_path / "none.sqlite")]) == 2
    assert "no store" in capsys.readouterr().err
    assert (
        cli.main(
            ["evaluate", "--policy", "/no/such/ckpt.pt", "--task", "pointtsp", "--store", str(tmp_path / "s.sqlite")]
        )
        == 2
    )
    assert "unknown policy" in capsys.readouterr().err


@pytest.mark.slow
def test_checkpoints_evaluate_reproducibly_and_only_on_their_task(tmp_path):
    from combrl.rl import Trainer, preset

    trainer = Trainer(
        "PointTSP",
        preset("ppo-0.99", "PointTSP", steps_per_update=128, num_envs=16, minibatch_size=64, epochs=1, hidden=16),
        seed=0,
        out=tmp_path / "run",
        preset="ppo-0.99",
        log=False,
    )
    trainer.train(128)
    trainer.close()
    path = str(trainer.checkpoint_path)
    a = evaluate(path, "PointTSP", seeds=SEEDS, episodes=2, seed=5)
    b = evaluate(path, "PointTSP", seeds=SEEDS, episodes=2, seed=5)
    assert a.method == "ppo-0.99@128"
    assert np.array_equal(a.returns, b.returns) and np.array_equal(a.lengths, b.lengths)
    with pytest.raises(PolicyError, match="trained on PointTSP, not TimedTSP"):
        evaluate(path, "TimedTSP", seeds=SEEDS)


def test_report_draws_learning_curves_from_training_runs(tmp_path):
    from combrl.evaluation.report import _learning_curves

    for method, seeds in (("ppo", ["0", "1"]), ("vd", [None])):
        for seed in seeds:
            folder = tmp_path / method / seed if seed else tmp_path / method
            folder.mkdir(parents=True)
            (folder / "progress.csv").write_text("frames,episode_return_mean\n100,1.0\n200,2.0\n300,\n400,4.0\n")
    by_task, skipped = _learning_curves(tmp_path)
    assert skipped == [] and list(by_task) == [None]  # plain run folders do not say their task
    curves = by_task[None]
    assert sorted(curves) == ["ppo", "vd"] and len(curves["ppo"]) == 2 and len(curves["vd"]) == 1
    frames, returns = curves["vd"][0]
    assert list(frames) == [100, 200, 400] and list(returns) == [1.0, 2.0, 4.0]  # blank rows skipped


def test_evaluation_map_curves_are_read_where_runs_logged_them_and_only_there(tmp_path):
    from combrl.evaluation.report import _learning_curves

    (tmp_path / "runs" / "ppo").mkdir(parents=True)
    (tmp_path / "runs" / "ppo" / "progress.csv").write_text(
        "frames,episode_return_mean,eval_return_mean\n100,1.0,\n200,2.0,5.0\n300,3.0,\n400,4.0,7.5\n"
    )
    (tmp_path / "runs" / "old").mkdir()  # logged before the column existed: no evaluation curve, no warning
    (tmp_path / "runs" / "old" / "progress.csv").write_text("frames,episode_return_mean\n100,1.0\n")
    by_task, skipped = _learning_curves(tmp_path / "runs", "eval_return_mean")
    assert skipped == [] and list(by_task[None]) == ["ppo"]
    frames, values = by_task[None]["ppo"][0]
    assert list(frames) == [200, 400] and list(values) == [5.0, 7.5]


def test_a_run_that_has_not_ended_an_episode_is_skipped_not_fatal(tmp_path):
    from combrl.evaluation.report import _learning_curves

    for method, log in (
        ("young", "frames,episode_return_mean\n100,\n200,nan\n"),
        ("old", "frames,episode_return_mean\n100,1.0\n"),
    ):
        (tmp_path / method).mkdir()
        (tmp_path / method / "progress.csv").write_text(log)
    by_task, skipped = _learning_curves(tmp_path)
    assert list(by_task[None]) == ["old"]
    assert len(skipped) == 1 and "young: no episode has ended yet" in skipped[0]


def test_the_improvement_table_reads_against_the_strongest_method_in_score_order():
    from combrl.evaluation.report import ScoreTable, improvement_table

    rng = np.random.default_rng(0)

    def table(method, level, seeds):
        returns = level + rng.normal(0, 1, size=(seeds, 20, 2))
        return ScoreTable(method, "PointTSP", tuple(range(seeds)), tuple(range(20)), returns, returns,
                          np.zeros(returns.shape, bool), [], 0)  # fmt: skip

    tables = [table("random", 0.0, 1), table("scripted", 25.0, 1), table("ppo", 10.0, 3)]
    lines = improvement_table(tables, None, baseline="random").splitlines()[2:]
    cells = [[c.strip() for c in line.split("|")[1:-1]] for line in lines]
    # Against the strongest (scripted), in the order of the scores; then against the chosen one.
    assert [(c[1], c[2]) for c in cells] == [
        ("ppo", "scripted (strongest)"), ("random", "scripted (strongest)"),
        ("scripted", "random (chosen baseline)"), ("ppo", "random (chosen baseline)"),
    ]  # fmt: skip
    p = {(c[1], c[2].split()[0]): float(c[3].split()[0]) for c in cells}
    assert p[("ppo", "scripted")] < 0.01 and p[("scripted", "random")] > 0.99  # not 0.000 the wrong way round
    assert all(c[4].startswith("1 seed") for c in cells)  # random and scripted have one seed each
