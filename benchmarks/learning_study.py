"""The learning study on the reference's learner: methods × training seeds × frame counts on one
task, each point evaluated on the store's protocol (SPEC §7: the 100 evaluation maps, 5 stochastic
episodes each), with 90 % confidence intervals over seeds and maps; CSV + PNG.

    python benchmarks/learning_study.py --task TimedTSP --methods ppo-0.99 zone-goals xy-goals \\
        --seeds 0 1 2 --frames 1000000 2000000 5000000 --until 1=2000000 2=2000000 --finish
    python benchmarks/learning_study.py --methods ppo-0.99 --frames 2000000 5000000 10000000 --finish

Methods are presets under their own names (the paper's learner, SPEC §8–9, ``learner`` column
``reference``), plus ``plan-following`` (the goal env's low level while the exact planner picks
goals). Earlier rows of the CSVs (``learner`` ``earlier``) came from the toolkit's learner before it
took up the reference's (summed entropy, ½ value loss, PyTorch init, bootstrapped horizon), one
seed each; they stay beside the new ones and their runs stay in ``study_runs/`` as they were.

What each run keeps (``benchmarks/results/study_runs/reference/<task>/<method>/seed<k>/``, committed):

* ``progress.csv``: per update the training return, the policy's σ, the losses, and every
  ``--eval-every`` updates the mean return on the first 10 evaluation maps (``eval_return_mean``);
* ``points/<frames>.pt``: the weights at each study point (no optimiser state);
* ``checkpoint.pt``: the full resume state, only while the run is unfinished: with ``--finish`` it is
  deleted once the run reaches its last point (``--until``), so a study resumes on any machine
  from what is committed and a finished run keeps no optimiser state;
* every evaluated episode in ``benchmarks/results/study_store_<task>.sqlite`` (method
  ``<method>@<frames>``, train seed = the run's seed), which ``combrl report --store`` reads; a
  Zone-goals point's episodes under rule-based high levels (``<method>@<frames>[<rule>]``) in
  ``study_store_<task>_high_level.sqlite``, and an ablation's (a method with ``+`` overrides) in
  ``study_store_<task>_ablation.sqlite``. Returns and zone entries only, no paths or per-step
  rewards (``evaluate(traces=False)``), and one file per task and kind: each stays a few MB.

The study goes breadth-first (every method and seed to the first frame count, then the next), and
writes the CSVs after every point, so a stopped study loses at most the point in progress.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path
from typing import IO, Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from ship_study_scores import point_summary, study_store

from combrl import envs
from combrl.envs._io import atomic_write
from combrl.envs._version import combrl_version
from combrl.envs.rendering import save_figure
from combrl.evaluation import BestKnownStore
from combrl.evaluation.runner import evaluate
from combrl.rl import PRESET_CONTROLLERS, PRESETS, Trainer, preset
from combrl.rl.training import trainer_class

RESULTS = Path("benchmarks/results")

METHODS: dict[str, tuple[str, str]] = {name: (name, PRESET_CONTROLLERS.get(name, "flat")) for name in PRESETS}
METHODS["plan-following"] = ("ppo-0.99", "plan-following")
"""name -> (preset, controller). A method may add ``+FIELD=VALUE`` overrides to a name, e.g.
``ppo-0.99+init=pytorch``: the reference's learner with one row put back as the toolkit's earlier
one (its ``learner`` column is then ``custom``), to find which of them holds PPO back."""


def method_setup(method: str) -> tuple[str, str, dict[str, Any]]:
    """(preset, controller, configuration overrides) of a study method name."""
    from combrl.cli import parse_overrides

    name, *items = method.split("+")
    if name not in METHODS:
        raise SystemExit(f"unknown method {name!r}; choose one of {', '.join(METHODS)} (with +FIELD=VALUE overrides)")
    preset_name, controller = METHODS[name]
    try:
        return preset_name, controller, dict(parse_overrides(items))
    except ValueError as error:
        raise SystemExit(f"method {method!r}: {error}") from None


def scripted_score(task: str) -> float:
    """The scripted controller's mean return on the 100 evaluation maps (``results/scripted.json``,
    ``benchmarks/scripted_scores.py``): the plots' reference line."""
    path = Path(__file__).resolve().parent / "results" / "scripted.json"
    return float(json.loads(path.read_text())["tasks"][task]["return_mean"])


FIELDS = [
    "method", "learner", "network", "preset", "seed", "frames", "eval_return_mean", "eval_success",
    "episodes", "train_s", "version", "evidence", "high_uniform", "high_nearest", "high_earliest_deadline",
]  # fmt: skip
"""``high_<rule>``: a Zone-goals point evaluated again with a rule in place of its learned high
level (the same low level, the same protocol): the ablation of the high level. ``evidence``: what
a row can be checked against: ``points+store`` (weights and every episode), ``run folder`` (an
earlier row whose run is committed), ``none (unverifiable)`` (an earlier row whose run was not kept)."""
SEED_FIELDS = ["method", "learner", "network", "frames", "seeds", "eval_return_mean", "ci_low", "ci_high", "episodes"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="PointTSP")
    parser.add_argument("--methods", nargs="+", default=["ppo-0.99"], help=f"of {', '.join(METHODS)}, +FIELD=VALUE")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[1_000_000, 2_000_000])
    parser.add_argument("--until", nargs="*", default=[], metavar="SEED=FRAMES",
                        help="a seed's last point (default: the largest --frames)")  # fmt: skip
    parser.add_argument("--finish", action="store_true", help="remove a run's resume state at its last point")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--eval-every", type=int, default=8, help="updates between evaluation-map curve points")
    parser.add_argument("--eval-maps", type=int, default=10)
    parser.add_argument("--runs", type=Path, default=RESULTS / "study_runs" / "reference")
    parser.add_argument("--stores", type=Path, default=None, help="folder of the study stores (default: the results')")
    args = parser.parse_args()
    args.stores = RESULTS if args.stores is None else args.stores
    for method in args.methods:  # every name and override checked before anything trains
        method_setup(method)
    task = envs.canonical_task_name(args.task)
    out = RESULTS / ("learning_study" + ("" if task == "PointTSP" else f"_{task}"))
    until = {seed: max(args.frames) for seed in args.seeds}
    for text in args.until:
        seed, _, frames = text.partition("=")
        until[int(seed)] = int(frames)
    rows = _read(out.with_suffix(".csv"), RESULTS / "study_runs" / ("" if task == "PointTSP" else task))
    for frames in sorted(args.frames):
        for seed in args.seeds:
            if frames > until[seed]:
                continue
            for method in args.methods:
                last = args.finish and frames == max(f for f in args.frames if f <= until[seed])
                if any(_is(r, method, seed) and r["frames"] >= frames for r in rows):  # measured before
                    resume_state = args.runs / task / method / f"seed{seed}" / "checkpoint.pt"
                    if last and resume_state.exists():  # finished now: the points and logs are its evidence
                        resume_state.unlink()
                    continue
                row = _point(task, method, seed, frames, args, last)
                rows = [r for r in rows if not (_is(r, method, seed) and r["frames"] == row["frames"])]
                rows.append(row)
                print(row, flush=True)
                _write(rows, out, task, args.stores)
                _update_docs()


def _update_docs() -> None:
    """The docs' generated blocks (the README's results table, docs/studies.md's tables, ...) and
    the package's study scores are made from the results files: when this study writes the
    committed ones, it writes those again too (tests fail when they differ), so each commit of
    study results carries its own docs."""
    if RESULTS.resolve() != (Path(__file__).resolve().parent / "results"):
        return  # a study into another folder (a test's) leaves the repository's docs alone
    import readme_results
    import ship_study_scores

    ship_study_scores.write()  # the package's copy of the study points (combrl report --compare studies)
    readme_results.write_pages()


def _is(row: dict, method: str, seed: int) -> bool:
    """``row`` is a point of this study's run of ``method`` and ``seed`` (not an earlier learner's)."""
    return (row["method"], row["seed"]) == (method, seed) and row["learner"] != "earlier"


def _point(task: str, method: str, seed: int, frames: int, args: argparse.Namespace, last: bool) -> dict[str, Any]:
    """Train ``method``'s run of ``seed`` on to ``frames`` (resuming it), keep its weights there,
    evaluate them on the protocol into the study store; the CSV row. ``last``: the run ends here
    (its resume state is removed)."""
    preset_name, controller, overrides = method_setup(method)
    run = args.runs / task / method / f"seed{seed}"
    start = time.perf_counter()
    if (run / "checkpoint.pt").exists():
        trainer = Trainer.resume(run)
    elif (run / "points").exists():
        raise SystemExit(f"{run} has study points but no resume state: it was finished; choose another --runs")
    else:
        config = preset(preset_name, task, **overrides)
        trainer = trainer_class(controller)(task, config, seed=seed, out=run, preset=preset_name, controller=controller)
        resolved = trainer.resolved_config()
        atomic_write(run / "config.json", json.dumps(resolved, indent=1) + "\n")
        trainer.write_config_text(resolved)
    trainer.eval_every, trainer.eval_maps = args.eval_every, args.eval_maps
    try:
        trainer.train(frames)
        point = trainer.save_weights(run / "points" / f"{trainer.frames}.pt")
        config = trainer.config
    finally:
        trainer.close()

    def evaluated(high_level: str = "learned") -> Any:
        learned = high_level == "learned"
        with BestKnownStore(study_store(args.stores, task, high_level=not learned, method=method)) as store:
            return evaluate(
                str(point),
                task,
                seeds=envs.EVALUATION_SEEDS,
                episodes=args.episodes,
                seed=0,
                store=store,
                method=f"{method}@{trainer.frames}" + ("" if learned else f"[{high_level}]"),
                train_seed=seed,
                version=combrl_version(),
                high_level=high_level,
                traces=False,
            )

    result = evaluated()
    ablation = {}
    if controller == "zone-goals" and "+" not in method:
        rules = ["uniform", "nearest"] + (["earliest-deadline"] if task == "TimedTSP" else [])
        for rule in rules:
            ablation[f"high_{rule.replace('-', '_')}"] = float(evaluated(rule).returns.mean())
    if last:
        (run / "checkpoint.pt").unlink()  # finished: the points and logs are the evidence
    return {
        "method": method,
        # Any override makes another method than the paper's preset, even one of a coefficient
        # that config.learner does not look at (it checks the learner's rules, not the preset's values).
        "learner": "custom" if overrides else config.learner,
        "network": f"{config.network}-{config.width}",
        "preset": preset_name,
        "seed": seed,
        "frames": trainer.frames,
        "eval_return_mean": float(result.returns.mean()),
        "eval_success": float(result.success.mean()),
        "episodes": args.episodes,
        "train_s": time.perf_counter() - start,
        "version": combrl_version(),
        "evidence": "points+store",
        **ablation,
    }


def _read(path: Path, earlier_runs: Path) -> list[dict[str, Any]]:
    """The CSV's rows; rows from before the learner column are the earlier learner's, seed 0, and
    their evidence is their run folder under ``earlier_runs`` if it was kept."""
    if not path.exists():
        return []
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    earlier = {"learner": "earlier", "seed": "0", "episodes": "1", "version": "", "preset": ""}
    parsed = []
    for r in rows:
        r = earlier | {k: v for k, v in r.items() if v not in (None, "")} if "learner" not in r else r
        r.setdefault("network", "small-64" if r["method"].endswith("-small") else "paper")
        if not r.get("evidence"):
            kept = (earlier_runs / r["method"] / "progress.csv").exists()
            reference = r["learner"] == "reference"
            r["evidence"] = "points+store" if reference else "run folder" if kept else "none (unverifiable)"
        parsed.append({k: _value(k, v) for k, v in r.items()})
    return parsed


def _value(key: str, text: str) -> Any:
    """A CSV cell as the row holds it: counts as int, figures as float, empty figures as ""."""
    if key in ("frames", "episodes", "seed"):
        return int(float(text))
    if key in ("eval_return_mean", "eval_success", "train_s") or (key.startswith("high_") and text):
        return float(text)
    return text


def seed_table(rows: list[dict[str, Any]], task: str, stores: Path) -> list[dict[str, Any]]:
    """Per (method, frames) of this study's runs (not the earlier learner's rows): the mean over
    seeds with a 90 % bootstrap interval over seeds and maps (SPEC §7), from the per-episode
    returns in the study stores in ``stores``."""
    points: dict[tuple[str, int], list[int]] = {}
    learners: dict[str, tuple[str, str]] = {}
    for r in rows:
        if r["learner"] != "earlier":
            points.setdefault((r["method"], r["frames"]), []).append(r["seed"])
            learners[r["method"]] = r["learner"], r["network"]
    table = []
    for (method, frames), seeds in sorted(points.items()):
        summary = point_summary(stores, task, method, frames, seeds)
        if summary is not None:
            table.append(
                {
                    "method": method,
                    "learner": learners[method][0],
                    "network": learners[method][1],
                    "frames": frames,
                    **summary,
                }
            )
    return table


def _write(rows: list[dict[str, Any]], out: Path, task: str, stores: Path) -> None:
    rows = sorted(rows, key=lambda r: (r["learner"] != "reference", r["method"], r["seed"], r["frames"]))

    def write(fields: list[str], data: list[dict[str, Any]]):
        def to(handle: IO[str]) -> None:
            writer = csv.DictWriter(handle, fieldnames=fields, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(data)

        return to

    atomic_write(out.with_suffix(".csv"), write(FIELDS, rows), newline="")
    table = seed_table(rows, task, stores)
    atomic_write(out.parent / f"{out.name}_seeds.csv", write(SEED_FIELDS, table), newline="")

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    for method in dict.fromkeys(r["method"] for r in table):
        pts = sorted(
            (r["frames"], r["eval_return_mean"], r["ci_low"], r["ci_high"]) for r in table if r["method"] == method
        )
        x, y, lo, hi = map(np.array, zip(*pts, strict=True))
        counts = sorted({len(r["seeds"].split()) for r in table if r["method"] == method})
        seeds = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}–{counts[-1]}"
        seeds += " seed" if seeds == "1" else " seeds"
        learner = next(r["learner"] for r in table if r["method"] == method)
        (line,) = ax.plot(x, y, marker="o", label=f"{method} ({learner} learner, {seeds}, 90 % CI)")
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2)
    for method in dict.fromkeys(r["method"] for r in rows if r["learner"] == "earlier"):
        pts = sorted(
            (r["frames"], r["eval_return_mean"]) for r in rows if r["method"] == method and r["learner"] == "earlier"
        )
        ax.plot(*zip(*pts, strict=True), ls=":", marker=".", alpha=0.6, label=f"{method} (earlier learner, 1 seed)")
    scripted = scripted_score(task)
    ax.axhline(scripted, ls="--", color="0.5", label=f"scripted controller ({scripted:.2f})")
    ax.set_xlabel("frames")
    ax.set_ylabel("mean return, 100 evaluation maps")
    ax.set_title(f"{task} learning study")
    # Beside the axes, not on them: with a dozen methods an inside legend hides the upper curves.
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    save_figure(fig, out.with_suffix(".png"))
    plt.close(fig)


if __name__ == "__main__":
    main()
