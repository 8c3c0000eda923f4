"""The README's headline results table and the docs' tables of measured figures, made from the
committed results files (never typed in).

Per task: the shipped best-known scores and certified bounds (``evaluation/data/best_known.json.gz``,
means over the 100 evaluation maps), the paper's best reported learned method
(``evaluation/data/paper_scores.json``) and the best learned point of this toolkit's studies
(``benchmarks/results/learning_study*.csv``). ``--write`` puts it into README.md between its markers;
the test suite fails when the README's copy differs from what this prints.

    python benchmarks/readme_results.py --write README.md --write-studies docs/studies.md \
        --write-speed docs/speed.md --write-planners docs/planners.md --write-training docs/training.md
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from combrl import envs
from combrl.envs._io import atomic_write
from combrl.evaluation.published import paper_scores
from combrl.evaluation.references import shipped_references

RESULTS = Path(__file__).resolve().parent / "results"
START, END = "<!-- results table: benchmarks/readme_results.py -->", "<!-- end of results table -->"
STUDY_START = "<!-- reference learner study table: benchmarks/readme_results.py -->"
STUDY_END = "<!-- end of reference learner study table -->"
SB3_START = "<!-- sb3 table: benchmarks/readme_results.py -->"
SB3_END = "<!-- end of sb3 table -->"
VERDICT_START = "<!-- reference learner verdict: benchmarks/readme_results.py -->"
VERDICT_END = "<!-- end of reference learner verdict -->"
SIGMA_CAP = 1.001
"""The paper network's largest σ (its std head is sigmoid + 1e-3)."""
SCRIPTED_START = "<!-- scripted controller table: benchmarks/readme_results.py -->"
SCRIPTED_END = "<!-- end of scripted controller table -->"
BOUNDS_START = "<!-- best-known against bounds table: benchmarks/readme_results.py -->"
BOUNDS_END = "<!-- end of best-known against bounds table -->"
BOUND_GOALS = {"PointTSP": 0.90, "TimedTSP": 0.85, "ColourMatch": 0.95}
"""The mean best-known / certified bound each task's shipped references were asked to reach."""
PLANNERS_START = "<!-- planner speed table: benchmarks/readme_results.py -->"
PLANNERS_END = "<!-- end of planner speed table -->"
TRAINING_START = "<!-- training speed table: benchmarks/readme_results.py -->"
TRAINING_END = "<!-- end of training speed table -->"
METHODS_START = "<!-- training speed per method table: benchmarks/readme_results.py -->"
METHODS_END = "<!-- end of training speed per method table -->"


def _csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open() as handle:
        return list(csv.DictReader(handle))


def _study_rows(task: str, suffix: str = "") -> list[dict[str, str]]:
    name = "learning_study" if task == "PointTSP" else f"learning_study_{task}"
    return _csv(RESULTS / f"{name}{suffix}.csv")


def _policy_std(task: str, method: str, seed: str, frames: str) -> float | None:
    """The low level's policy σ logged at the update that ended at ``frames``."""
    log = RESULTS / "study_runs" / "reference" / task / method / f"seed{seed}" / "progress.csv"
    row = next((r for r in _csv(log) if r["frames"] == frames and r.get("policy_std")), None)
    return float(row["policy_std"]) if row else None


def studies_table() -> str:
    """Every point of the studies on the reference's learner: the mean over the seeds measured with
    its 90 % bootstrap interval over seeds and maps (``learning_study*_seeds.csv``), the policy's σ
    at that point, and for Zone-goals the same low level under rule-based high levels."""
    lines = [
        "| task | method | frames | seeds | mean return [90 % CI] | policy σ | "
        "high level uniform / nearest / earliest deadline |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in envs.TASKS:
        points = _study_rows(task)
        for row in _study_rows(task, "_seeds"):
            if row["learner"] != "reference":
                continue
            same = [r for r in points if (r["method"], r["frames"]) == (row["method"], row["frames"])]
            same = [r for r in same if r["learner"] == "reference"]
            sigmas = [s for r in same if (s := _policy_std(task, r["method"], r["seed"], r["frames"])) is not None]
            sigma = f"{np.mean(sigmas):.2f}" if sigmas else "—"
            rules = ["high_uniform", "high_nearest", "high_earliest_deadline"]
            ablation = " / ".join(
                f"{np.mean([float(r[k]) for r in same]):.2f}" if all(r.get(k) for r in same) else "—" for k in rules
            )
            lines.append(
                f"| {task} | {row['method']} | {int(row['frames']) / 1e6:.2f} M | {row['seeds']} | "
                f"{float(row['eval_return_mean']):.2f} [{float(row['ci_low']):.2f}, {float(row['ci_high']):.2f}] | "
                f"{sigma} | {ablation if 'zone-goals' in row['method'] else '—'} |"
            )
    return "\n".join(lines) + "\n"


def verdict() -> str:
    """Whether flat PPO's plateau and σ at its cap are gone on the reference learner (issue 25),
    read off the committed points: flat PPO γ 0.99 on PointTSP, seed 0, against the earlier
    learner's paper preset at the same frames."""
    points = [r for r in _study_rows("PointTSP") if r["method"] == "ppo-0.99" and r["seed"] == "0"]
    points = sorted((r for r in points if r["learner"] == "reference"), key=lambda r: int(r["frames"]))
    if not points:
        return "The reference learner has no PointTSP point yet.\n"
    earlier = {
        r["frames"]: float(r["eval_return_mean"]) for r in _study_rows("PointTSP") if r["method"] == "ppo-0.99-paper"
    }
    steps = []
    for r in points:
        sigma = _policy_std("PointTSP", "ppo-0.99", "0", r["frames"])
        was = f" (earlier learner {earlier[r['frames']]:.2f})" if r["frames"] in earlier else ""
        shown = "" if sigma is None else f", σ {sigma:.2f}"
        steps.append(f"{float(r['eval_return_mean']):.2f} at {int(r['frames']) / 1e6:.2f} M frames{shown}{was}")
    last = points[-1]
    sigma = _policy_std("PointTSP", "ppo-0.99", "0", last["frames"])
    at_cap = sigma is not None and sigma >= 0.9 * SIGMA_CAP
    below = last["frames"] in earlier and float(last["eval_return_mean"]) < earlier[last["frames"]]
    longest = max(earlier, key=int) if earlier else None
    plateau = (
        "is not shown gone: the return is still below the earlier learner's at the same frames (which stayed "
        f"at {earlier[longest]:.2f} up to {int(longest) / 1e6:.2f} M frames)"
        if below and longest is not None
        else "cannot be judged from these points"
    )
    return (
        "On the reference's learner, flat PPO γ 0.99 (paper preset, PointTSP, seed 0) returns "
        + "; ".join(steps)
        + f". σ at its cap is {'not ' if at_cap else ''}gone (the cap is {SIGMA_CAP}). The plateau {plateau}; "
        + f"the study runs on to {STUDY_TARGET_FRAMES / 1e6:.0f} M frames.\n"
    )


STUDY_TARGET_FRAMES = 10_000_000
"""Where benchmarks/reference_studies.sh takes flat PPO on PointTSP."""


def _run_folder(task: str, row: dict[str, str]) -> Path:
    """Where a study point's run (its logs and weights, the evidence) is kept."""
    runs = RESULTS / "study_runs"
    if row.get("learner") == "reference":
        return runs / "reference" / task / row["method"] / f"seed{row['seed']}"
    return runs / ("" if task == "PointTSP" else task) / row["method"]


def headline_table() -> str:
    references = shipped_references()
    lines = [
        "| task | best-known return | certified bound | best-known / bound | paper's best learned | "
        "best learned in our studies (seed 0) |",
        "|---|---|---|---|---|---|",
    ]
    for task in envs.TASKS:
        rows = [r for r in references if r["task"] == task]
        best = np.mean([r["best_return"] for r in rows])
        bound = np.mean([r["upper_bound"] for r in rows])
        paper = max(paper_scores(task), key=lambda s: s.mean_return)
        study = max(_study_rows(task), key=lambda r: float(r["eval_return_mean"]), default=None)
        ours = "—"
        if study is not None:
            learner = study.get("learner") or "earlier"
            ours = (
                f"{float(study['eval_return_mean']):.2f} ({study['method']}, "
                f"{int(study['frames']) / 1e6:.1f} M frames, {learner} learner"
                + ("" if _run_folder(task, study).is_dir() else "; no run folder was kept: unverifiable")
                + ")"
            )
        lines.append(
            f"| {task} | **{best:.2f}** | {bound:.2f} | {best / bound:.3f} | "
            f"{paper.mean_return:.2f} ({paper.name}, {paper.frames // 1_000_000} M frames) | {ours} |"
        )
    return "\n".join(lines) + "\n"


def sb3_table() -> str:
    """``benchmarks/results/sb3_vecenv.json`` as a table: env steps/s of SB3VecEnv against
    DummyVecEnv at each count."""
    import json

    report = json.loads((RESULTS / "sb3_vecenv.json").read_text())
    lines = ["| envs | SB3VecEnv | DummyVecEnv | ratio |", "|---|---|---|---|"]
    for row in report["rows"]:
        lines.append(
            f"| {row['n']} | {row['sb3vecenv_steps_per_s']:,.0f} | {row['dummyvecenv_steps_per_s']:,.0f} | "
            f"{row['ratio']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def training_table() -> str:
    """``benchmarks/results/training.json`` as a table: end-to-end PPO per network and task."""
    import json

    report = json.loads((RESULTS / "training.json").read_text())
    lines = [
        "| network (width, parameters) | task | frames/s | collection s / update | update s / update | "
        "update only, frames/s | env alone, frames/s | collection / env alone |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for network, tasks in report["results"].items():
        for task, r in tasks.items():
            lines.append(
                f"| {network} ({r['width']}, {r['parameters']:,}) | {task} | {r['frames_per_s']:,.0f} | "
                f"{r['collect_s']:.2f} | {r['update_s']:.2f} | {r['update_frames_per_s']:,.0f} | "
                f"{r['env_only_frames_per_s']:,.0f} | {r['collect_over_env']:.2f} |"
            )
    return "\n".join(lines) + "\n"


def training_methods_table() -> str:
    """``benchmarks/results/training_hrl.json`` as a table: each preset's end-to-end frames/s
    and its ratio to flat PPO's in the same run."""
    import json

    report = json.loads((RESULTS / "training_hrl.json").read_text())
    tasks = list(envs.TASKS)
    lines = ["| preset | trains | width | envs × steps | " + " | ".join(tasks) + " |", "|---" * (4 + len(tasks)) + "|"]
    for method, by_task in report["results"].items():
        first = by_task[tasks[0]]
        shape = f"{first['num_envs']} × {first['steps_per_update'] // first['num_envs']:,}"
        cells = [f"{by_task[t]['frames_per_s']:,.0f} ({by_task[t]['over_flat']:.2f}×)" for t in tasks]
        lines.append(f"| {method} | {first['controller']} | {first['width']} | {shape} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


_BACKENDS = {
    ("PointTSP", "exact"): "exact (Held–Karp, numpy)",
    ("TimedTSP", "exact"): "exact (deadline programme)",
    ("ColourMatch", "exact"): "exact (Dijkstra)",
    ("PointTSP", "ortools"): "OR-Tools (GLS, 1 s limit)",
    ("TimedTSP", "ortools"): "OR-Tools (1 s limit)",
    ("PointTSP", "python-tsp-heuristic"): "python-tsp local search",
    ("PointTSP", "python-tsp"): "python-tsp exact DP",
}
"""How the planner benchmark's (task, backend) keys read in the docs."""


def scripted_table() -> str:
    """``benchmarks/results/scripted.json`` as a table: the scripted controller on the evaluation
    maps against the certified bounds, beside the paper's best learned method."""
    import json

    report = json.loads((RESULTS / "scripted.json").read_text())
    lines = [
        "| task | mean return | mean certified upper bound | mean return / bound | success | "
        "solve's wall time (s) | paper's best learned |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, r in report["tasks"].items():
        paper = max(paper_scores(task), key=lambda score: score.mean_return)
        lines.append(
            f"| {task} | **{r['return_mean']:.2f}** | {r['bound_mean']:.2f} | {r['return_over_bound_mean']:.3f} | "
            f"{r['success']:.2f} | {r['seconds']:.0f} | {paper.mean_return:.2f} ({paper.name}) |"
        )
    return "\n".join(lines) + "\n"


def bounds_table() -> str:
    """The shipped best-known scores against their certified bounds, per task (means over the 100
    evaluation maps), beside the scripted controller's return (``scripted.json``) and the goal."""
    import json

    scripted = json.loads((RESULTS / "scripted.json").read_text())["tasks"]
    references = shipped_references()
    lines = [
        "| task | scripted return | best-known return | certified bound | best-known / bound | "
        "worst map / bound | goal |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in envs.TASKS:
        rows = [r for r in references if r["task"] == task]
        ratios = np.array([r["best_return"] / r["upper_bound"] for r in rows])
        goal = BOUND_GOALS[task]
        lines.append(
            f"| {task} | {scripted[task]['return_mean']:.3f} | **{np.mean([r['best_return'] for r in rows]):.3f}** | "
            f"{np.mean([r['upper_bound'] for r in rows]):.3f} | **{ratios.mean():.3f}** | {ratios.min():.3f} | "
            f"{goal:.2f} ({'met' if ratios.mean() >= goal else 'missed'}) |"
        )
    return "\n".join(lines) + "\n"


def planners_table() -> str:
    """``benchmarks/results/planners.json`` as a table: each backend's runtime (ms) and gap."""
    import json

    report = json.loads((RESULTS / "planners.json").read_text())

    def ms(value: float) -> str:
        return f"{value:.0f}" if value >= 100 else f"{value:.1f}"

    def gap(value: float | None) -> str:
        return "—" if value is None else f"{value:.3f}"

    lines = ["| task | backend | runtime median | runtime max | gap mean | gap max |", "|---|---|---|---|---|---|"]
    for task, backends in report["tasks"].items():
        for backend, r in backends.items():
            name = _BACKENDS.get((task, backend), backend)
            if r["n"] != report["instances"]:
                name += f" ({r['n']} maps)"
            lines.append(
                f"| {task} | {name} | {ms(r['runtime_ms_median'])} | {ms(r['runtime_ms_max'])} | "
                f"{gap(r['gap_mean'])} | {gap(r['gap_max'])} |"
            )
    return "\n".join(lines) + "\n"


def _between(text: str, start: str, end: str, table: str) -> str:
    head, found, rest = text.partition(start + "\n")
    _, found_end, tail = rest.partition(end)
    if not found or not found_end:
        raise ValueError(f"the page needs the markers {start!r} and {end!r}")
    return head + start + "\n" + table + end + tail


def with_table(readme: str) -> str:
    """``readme`` with the text between the markers replaced by today's table (and the reference
    learner's verdict under it)."""
    return _between(_between(readme, START, END, headline_table()), VERDICT_START, VERDICT_END, verdict())


def with_studies_table(page: str) -> str:
    """``docs/studies.md`` with its table of the reference learner's points brought up to date."""
    return _between(page, STUDY_START, STUDY_END, studies_table())


def with_sb3_table(page: str) -> str:
    """``docs/speed.md`` with the SB3 benchmark's table from its JSON."""
    return _between(page, SB3_START, SB3_END, sb3_table())


def with_planners_table(page: str) -> str:
    """``docs/planners.md`` with the scripted controller's and the planner benchmark's tables."""
    page = _between(page, SCRIPTED_START, SCRIPTED_END, scripted_table())
    page = _between(page, BOUNDS_START, BOUNDS_END, bounds_table())
    return _between(page, PLANNERS_START, PLANNERS_END, planners_table())


def with_training_tables(page: str) -> str:
    """``docs/training.md`` with its two speed tables from the training benchmark's JSON."""
    page = _between(page, TRAINING_START, TRAINING_END, training_table())
    return _between(page, METHODS_START, METHODS_END, training_methods_table())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", type=Path, help="put the table into this README")
    parser.add_argument("--write-studies", type=Path, help="put the study table into this page (docs/studies.md)")
    parser.add_argument("--write-speed", type=Path, help="put the SB3 benchmark's table into this page (docs/speed.md)")
    parser.add_argument("--write-planners", type=Path, help="put the planner speed table into docs/planners.md")
    parser.add_argument("--write-training", type=Path, help="put the training speed tables into docs/training.md")
    args = parser.parse_args()
    if all(
        page is None
        for page in (args.write, args.write_studies, args.write_speed, args.write_planners, args.write_training)
    ):
        print(headline_table() + "\n" + studies_table(), end="")
    if args.write is not None:
        atomic_write(args.write, with_table(args.write.read_text()))
    if args.write_studies is not None:
        atomic_write(args.write_studies, with_studies_table(args.write_studies.read_text()))
    if args.write_speed is not None:
        atomic_write(args.write_speed, with_sb3_table(args.write_speed.read_text()))
    if args.write_planners is not None:
        atomic_write(args.write_planners, with_planners_table(args.write_planners.read_text()))
    if args.write_training is not None:
        atomic_write(args.write_training, with_training_tables(args.write_training.read_text()))


if __name__ == "__main__":
    main()
