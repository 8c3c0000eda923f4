"""The README's headline results table and the docs' tables of measured figures, made from the
committed results files (never typed in).

Per task: the shipped best-known scores and certified bounds (``evaluation/data/best_known.json.gz``,
means over the 100 evaluation maps), the paper's best reported learned method
(``evaluation/data/paper_scores.json``) and the best learned point of this toolkit's studies
(``benchmarks/results/learning_study*.csv``). The other blocks (:data:`BLOCKS`) are the docs' tables
of measured figures. ``--write`` puts each between its markers in its page; the test suite fails
when a page's copy differs from what this makes.

    python benchmarks/readme_results.py --write
"""

from __future__ import annotations

import argparse
import csv
import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import scipy.stats
import ship_study_scores
from _common import cycle_share  # benchmarks/ is on the path: run as a script, or as the docs test loads it

from combrl import envs
from combrl.envs._io import atomic_write
from combrl.evaluation.published import paper_scores
from combrl.evaluation.references import shipped_references

RESULTS = Path(__file__).resolve().parent / "results"
ROOT = RESULTS.parents[1]
SIGMA_CAP = 1.001
"""The paper network's largest σ (its std head is sigmoid + 1e-3)."""
BOUND_GOALS = {"PointTSP": 0.90, "TimedTSP": 0.85, "ColourMatch": 0.95}
"""The mean best-known / certified bound each task's shipped references were asked to reach."""


def _csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open() as handle:
        return list(csv.DictReader(handle))


def _json(name: str) -> Any:
    """A results file (``benchmarks/results/NAME``) as its JSON."""
    return json.loads((RESULTS / name).read_text())


def _jsonl(name: str) -> list[dict[str, Any]]:
    """A results file of one JSON row a line."""
    return [json.loads(line) for line in (RESULTS / name).read_text().splitlines()]


def _study_rows(task: str, suffix: str = "") -> list[dict[str, str]]:
    name = "learning_study" if task == "PointTSP" else f"learning_study_{task}"
    return _csv(RESULTS / f"{name}{suffix}.csv")


def _policy_std(task: str, method: str, seed: str, frames: str) -> float | None:
    """The low level's policy σ logged at the update that ended at ``frames``."""
    log = RESULTS / "study_runs" / "reference" / task / method / f"seed{seed}" / "progress.csv"
    row = next((r for r in _csv(log) if r["frames"] == frames and r.get("policy_std")), None)
    return float(row["policy_std"]) if row else None


def _policy_stds(task: str, method: str, seeds: list[str], frames: str) -> list[float]:
    """The σ logged at ``frames`` by each of ``seeds``' runs of ``method`` that logged one."""
    return [s for seed in seeds if (s := _policy_std(task, method, seed, frames)) is not None]


def _mean_ci(row: dict[str, str]) -> str:
    """A seeds-table row's mean return with its 90 % interval: ``mean [low, high]``."""
    return f"{float(row['eval_return_mean']):.2f} [{float(row['ci_low']):.2f}, {float(row['ci_high']):.2f}]"


def studies_table() -> str:
    """Every point of the studies on the reference's learner: the mean over the seeds measured with
    its 90 % bootstrap interval over seeds and maps (``learning_study*_seeds.csv``), the policy's σ
    at that point, and for Zone-goals the same low level under rule-based high levels."""
    lines = [
        "| task | method | learner, network | frames | seeds | mean return [90 % CI] | policy σ | "
        "high level uniform / nearest / earliest deadline |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task in envs.TASKS:
        points = _study_rows(task)
        for row in _study_rows(task, "_seeds"):
            if row["learner"] != "reference":
                continue
            same = [r for r in points if (r["method"], r["frames"]) == (row["method"], row["frames"])]
            same = [r for r in same if r["learner"] == "reference"]
            sigmas = _policy_stds(task, row["method"], [r["seed"] for r in same], row["frames"])
            sigma = f"{np.mean(sigmas):.2f}" if sigmas else "—"
            rules = ["high_uniform", "high_nearest", "high_earliest_deadline"]
            ablation = " / ".join(
                f"{np.mean([float(r[k]) for r in same]):.2f}" if all(r.get(k) for r in same) else "—" for k in rules
            )
            network = ", ".join(sorted({f"{r['learner']}, {r['network']}" for r in same}))
            lines.append(
                f"| {task} | {row['method']} | {network} | {int(row['frames']) / 1e6:.2f} M | {row['seeds']} | "
                f"{_mean_ci(row)} | "
                f"{sigma} | {ablation if 'zone-goals' in row['method'] else '—'} |"
            )
    return "\n".join(lines) + "\n"


ABLATIONS = {
    "": "the reference's learner",
    "+init=pytorch": "PyTorch's default initialisation",
    "+entropy=sum": "entropy summed over the action's dimensions",
    "+horizon_end=bootstrap": "bootstrapped from V(s_H) at the horizon",
    "+stagger_starts=false": "256 envs start together: each batch sees one eighth of the horizon",
    "+value_coef=0.25": "the critic at half the weight (the earlier ½ on (V − R)²)",
}
"""PointTSP flat PPO γ 0.99 (``ppo-0.99`` + the suffix): the reference's learner with one row put back
as the earlier learner had it, and what that row is."""

ABLATION_EXTRAS = {
    "+" + "+".join(suffix.removeprefix("+") for suffix in ABLATIONS if suffix): (
        "all five together: the earlier learner's flat PPO, row for row"
    ),
    "+num_envs=16": "the reference's own collection: 16 envs × 4 000 steps (whole episodes), nothing put back",
}
"""The ablation table's last rows: every row put back at once, and the reference's learner on the
reference code's batch shape instead of 256 envs with staggered starts (both hold every phase of
the horizon; SPEC §8)."""


def ablation_table() -> str:
    """The PointTSP ablation (learner ``custom``): each row of the earlier learner put back alone
    into the reference's learner, seed 0 (the reference learner's own row: every seed measured, named when
    more than seed 0), the mean return with its 90 % bootstrap interval over maps
    at each point measured, and σ at the last point (the mean over its seeds)."""
    rows = [
        r for r in _study_rows("PointTSP", "_seeds") if r["method"].startswith("ppo-0.99") and r["learner"] != "earlier"
    ]
    frames = _frames_columns(rows)
    lines = [
        "| run | put back | " + " | ".join(f"{int(f) / 1e6:.2f} M" for f in frames) + " | policy σ at the last point |",
        "|---" * (3 + len(frames)) + "|",
    ]
    for suffix, what in (ABLATIONS | ABLATION_EXTRAS).items():
        method = f"ppo-0.99{suffix}"
        points = {r["frames"]: r for r in rows if r["method"] == method}
        cells = [
            _mean_ci(p) + ("" if p["seeds"] == "0" else f" (seeds {p['seeds']})") if (p := points.get(f)) else "—"
            for f in frames
        ]
        last = max(points, key=int) if points else None
        # Over the seeds the last point holds, as in the studies table.
        sigmas = _policy_stds("PointTSP", method, points[last]["seeds"].split(), last) if last else []
        sigma = f"{np.mean(sigmas):.2f}" if sigmas else "—"
        lines.append(f"| {method} | {what} | {' | '.join(cells)} | {sigma} |")
    return "\n".join(lines) + "\n"


def verdict() -> str:
    """Whether flat PPO's plateau and σ at its cap are gone on the reference learner (issue 25),
    read off the committed points: flat PPO γ 0.99 on PointTSP and on TimedTSP, the mean over its
    seeds at each point and σ over them, against the earlier learner's paper preset (one seed),
    whose return stayed flat from 2 M to 5 M frames on both: the plateau is judged from the points
    past 2 M frames. Then the PointTSP ablation."""
    return (
        _flat_verdict("PointTSP", "On the reference's learner, flat PPO γ 0.99 (paper preset, PointTSP)")
        + _ablation_verdict()
        + " "
        + _flat_verdict("TimedTSP", "On TimedTSP the same flat PPO")
        + "\n"
    )


def _flat_verdict(task: str, subject: str) -> str:
    """The verdict's sentences on ``task``'s flat PPO, the first naming it as ``subject``."""
    points = [r for r in _study_rows(task, "_seeds") if r["method"] == "ppo-0.99"]
    points = sorted((r for r in points if r["learner"] == "reference"), key=lambda r: int(r["frames"]))
    if not points:
        return f"The reference learner has no {task} point yet."
    earlier = sorted(
        (int(r["frames"]), float(r["eval_return_mean"])) for r in _study_rows(task) if r["method"] == "ppo-0.99-paper"
    )
    steps = []
    for r in points:
        seeds = r["seeds"].split()
        was = next((f" (earlier learner {value:.2f})" for frames, value in earlier if frames == int(r["frames"])), "")
        steps.append(f"{_mean_ci(r)} at {int(r['frames']) / 1e6:.2f} M frames (seed{'s' * (len(seeds) > 1)} "
                     f"{r['seeds']}){was}")  # fmt: skip
    last = _policy_stds(task, "ppo-0.99", points[-1]["seeds"].split(), points[-1]["frames"])
    sigma = (
        "is not measured"
        if not last
        else f"{'is not gone' if max(last) >= 0.9 * SIGMA_CAP else 'is gone'}: σ {min(last):.2f}"
        + (f"–{max(last):.2f} over the seeds" if len(last) > 1 else "")
        + f" at the last point (the cap is {SIGMA_CAP})"
    )
    return (
        f"{subject} returns "
        + "; ".join(steps)
        + f". σ near its cap {sigma}. The plateau {_plateau(points, earlier, task=task)}"
    )


def _plateau(
    points: list[dict[str, str]],
    earlier: list[tuple[int, float]],
    restrict: Callable[[dict[str, str], list[str], str], dict[str, str]] | None = None,
    task: str = "PointTSP",
) -> str:
    """Whether the reference learner's return still climbs past 2 M frames, where the earlier
    learner's stayed flat: its last point against its first at or past 2 M, both on the seeds
    the last one has (a run on to 10 M is one seed; the 2 M point's mean over three seeds would
    compare other runs). ``restrict`` makes a point's row over fewer seeds (default: from the
    study store of ``task``, :func:`_restricted`)."""
    flat = " → ".join(f"{value:.2f}" for frames, value in earlier if frames >= 2_000_000)
    span = [frames for frames, _ in earlier if frames >= 2_000_000]
    was = f"the earlier learner's ran flat from {span[0] / 1e6:.2f} to {span[-1] / 1e6:.2f} M frames ({flat})"
    late = [r for r in points if int(r["frames"]) >= 2_000_000]
    target = STUDY_TARGET_FRAMES[task] / 1e6
    if len(late) < 2:
        return (
            f"cannot be judged yet: {was}, and the reference learner has no point past"
            f" {int(late[0]['frames']) / 1e6:.2f} M frames yet; the study runs on to {target:.0f} M."
            if late
            else f"cannot be judged yet: {was}; the study runs on to {target:.0f} M frames."
        )
    first, last = late[0], late[-1]
    seeds = sorted(set(first["seeds"].split()) & set(last["seeds"].split()), key=int)
    if not seeds:
        return (
            f"cannot be judged yet: no seed has both its {int(first['frames']) / 1e6:.2f} M and its last point; {was}."
        )
    on = ""
    if any(sorted(r["seeds"].split(), key=int) != seeds for r in (first, last)):
        first, last = ((restrict or _restricted)(r, seeds, task) for r in (first, last))
        on = (
            f" on seed {seeds[0]} (the one both points have; intervals over its maps)"
            if len(seeds) == 1
            else f" on seeds {' '.join(seeds)} (those both points have)"
        )
    start, end = float(first["eval_return_mean"]), float(last["eval_return_mean"])
    climbed = end > 1.1 * start and float(last["ci_low"]) > float(first["ci_high"])
    return (
        f"is {'gone' if climbed else 'not gone'}{on}: from {int(first['frames']) / 1e6:.2f} to"
        f" {int(last['frames']) / 1e6:.2f} M frames the return goes {_mean_ci(first)} → {_mean_ci(last)}"
        f" ({'the intervals apart' if climbed else 'within 10 % or with overlapping intervals'}), where {was}."
    )


def _restricted(row: dict[str, str], seeds: list[str], task: str) -> dict[str, str]:
    """A row of ``task``'s seeds table made again over ``seeds`` only: its mean and 90 % interval
    over those seeds and the maps, from the study store's episodes."""
    summary = ship_study_scores.point_summary(RESULTS, task, row["method"], row["frames"], seeds)
    if summary is None or summary["seeds"] != " ".join(map(str, sorted(map(int, seeds)))):
        raise ValueError(f"the study store lacks {row['method']} at {row['frames']} frames for seeds {seeds}")
    return {**row, **{key: str(value) for key, value in summary.items()}}


def _ablation_verdict() -> str:
    """One sentence on the PointTSP ablation at the most frames any of its runs has reached, and
    whether one seed each can show a row's effect: the spread of the reference learner's own
    training seeds at those frames, once more than one is measured."""
    rows = [r for r in _study_rows("PointTSP") if r["learner"] != "earlier"]
    means = {(r["method"], r["frames"]): float(r["eval_return_mean"]) for r in rows if r["seed"] == "0"}
    put_back = [f"ppo-0.99{suffix}" for suffix in ABLATIONS if suffix]
    reached = [frames for method, frames in means if method in put_back]
    if not reached:
        return ""
    frames = max(reached, key=int)
    measured = sorted((m for m in put_back if (m, frames) in means), key=lambda m: -means[m, frames])
    base = means.get(("ppo-0.99", frames))
    against = f" against {base:.2f} for the reference's learner on seed 0" if base is not None else ""
    seeds = [
        float(r["eval_return_mean"])
        for r in rows
        if (r["method"], r["learner"], r["frames"]) == ("ppo-0.99", "reference", frames)
    ]
    low, high = (min(seeds), max(seeds)) if seeds else (0.0, 0.0)
    outside = [m for m in measured if not low <= means[m, frames] <= high]
    one_seed = " These are one training seed each (seed 0)"
    spread = (
        f"{one_seed}; the reference learner's {len(seeds)} training seeds span"
        f" {low:.2f}–{high:.2f} there (so few seeds bound the spread from below, not above):"
        f" {len(measured) - len(outside)} of {len(measured)} rows lie inside that span, where one seed cannot"
        " tell a row's effect from a seed's"
        + (
            "; outside it: "
            + ", ".join(f"{m.removeprefix('ppo-0.99')} ({means[m, frames]:.2f})" for m in outside)
            + "."
            if outside
            else "."
        )
        if len(seeds) > 1
        else f"{one_seed}, and the reference learner's spread over seeds on PointTSP is not measured yet:"
        " until it is, a difference here is not evidence of a row's effect."
    )
    seeds_rows = {(r["method"], r["frames"]): r for r in _study_rows("PointTSP", "_seeds")}

    def placed(value: float) -> str:
        if len(seeds) < 2:
            return ""
        return ", " + ("above" if value > high else "below" if value < low else "inside") + " that span"

    extras = ""
    for suffix, what in ABLATION_EXTRAS.items():
        if row := seeds_rows.get((f"ppo-0.99{suffix}", frames)):
            each = [(seed, float(r["eval_return_mean"])) for r in rows for seed in row["seeds"].split()
                    if (r["method"], r["frames"], r["seed"]) == (f"ppo-0.99{suffix}", frames, seed)]  # fmt: skip
            mean = f"; mean {float(row['eval_return_mean']):.2f}" if len(each) > 1 else ""
            extras += (
                f" {what.split(':')[0].capitalize()}: "
                + ", ".join(f"{value:.2f} (seed {seed}{placed(value)})" for seed, value in each)
                + f"{mean}."
            )
    return (
        f" Each row of the earlier learner put back alone ({len(measured)} of {len(put_back)} measured at "
        f"{int(frames) / 1e6:.2f} M frames, [Learning studies](docs/studies.md)): "
        + ", ".join(f"{m.removeprefix('ppo-0.99')} {means[m, frames]:.2f}" for m in measured)
        + f"{against}."
        + spread
        + extras
    )


STUDY_TARGET_FRAMES = {"PointTSP": 10_000_000, "TimedTSP": 5_000_000}
"""Where benchmarks/reference_studies.sh takes flat PPO (seed 0) on each task."""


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
    report = _json("sb3_vecenv.json")
    lines = ["| envs | SB3VecEnv | DummyVecEnv | ratio |", "|---|---|---|---|"]
    for row in report["rows"]:
        lines.append(
            f"| {row['n']} | {row['sb3vecenv_steps_per_s']:,.0f} | {row['dummyvecenv_steps_per_s']:,.0f} | "
            f"{row['ratio']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def training_table() -> str:
    """``benchmarks/results/training.json`` as a table: end-to-end PPO per network and task."""
    report = _json("training.json")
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
    report = _json("training_hrl.json")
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
    report = _json("scripted.json")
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
    scripted = _json("scripted.json")["tasks"]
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
    report = _json("planners.json")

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


def evaluation_table() -> str:
    """``benchmarks/results/evaluation.json`` as a table: each policy's evaluation against the env
    stepped alone for as many steps, in the same run."""
    report = _json("evaluation.json")
    lines = ["| policy | env steps | wall time | env only | ratio |", "|---|---|---|---|---|"]
    for r in report["results"]:
        lines.append(
            f"| {r['policy']} | {r['env_steps']:,} | {r['wall_s_median']:.1f} s | {r['env_only_s_median']:.1f} s | "
            f"{r['ratio_to_env_only']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def throughput_table() -> str:
    """``benchmarks/results/env_throughput.json`` as a table: the batched env against MuJoCo
    stepped alone and against Gymnasium's SyncVectorEnv, in the same run."""
    report = _json("env_throughput.json")
    lines = [
        "| B | threads | raw MuJoCo | batched env | batched / raw | batched / SyncVectorEnv(16) |",
        "|---|---|---|---|---|---|",
    ]
    for r in report["results"]:
        lines.append(
            f"| {r['B']} | {r['threads']} | {r['raw_steps_per_s']:,.0f} | {r['batched_steps_per_s']:,.0f} | "
            f"{r['batched_over_raw']:.2f} | {r['batched_over_sync16']:.1f} |"
        )
    return (
        "\n".join(lines)
        + f"\n\nSyncVectorEnv over 16 single envs: {report['sync16_steps_per_s']:,.0f} steps/s in the same run.\n"
    )


def tsptw_table() -> str:
    """``benchmarks/results/tsptw_exact.json`` as a table: the exact TSPTW programme's median /
    largest milliseconds per instance, by customers and window width."""
    report = _json("tsptw_exact.json")
    widths = sorted({r["width"] for r in report["results"]})
    lines = [
        "| customers | " + " | ".join(f"w = {w}" if i == 0 else str(w) for i, w in enumerate(widths)) + " |",
        "|---" * (1 + len(widths)) + "|",
    ]
    for customers in sorted({r["customers"] for r in report["results"]}):
        cells = {r["width"]: r for r in report["results"] if r["customers"] == customers}
        row = [
            f"{cells[w]['median_s'] * 1e3:.1f} / {cells[w]['max_s'] * 1e3:.1f}"
            if w in cells and cells[w]["solved"]
            else "—"
            for w in widths
        ]
        lines.append(f"| {customers} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def bound_speed_table() -> str:
    """``benchmarks/results/bounds.json`` as a table: the straight-line and the inertial bound's
    time per map and how much the inertial one lowers the bound, per task."""
    report = _json("bounds.json")
    lines = [
        "| task | straight-line bound, ms a map | inertial bound, ms a map | inertial / straight-line time | "
        "straight-line bound | inertial bound | lowered by |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, r in report["tasks"].items():
        lines.append(
            f"| {task} | {r['straight_ms_median']:.1f} | {r['inertial_ms_median']:,.0f} | "
            f"{r['inertial_over_straight_time']:.0f}× | {r['straight_bound_mean']:.2f} | "
            f"{r['inertial_bound_mean']:.2f} | {r['tightening_mean']:.2f} |"
        )
    tables = f"The certificate tables are built once per process, in {report['certificate_tables_s']:.1f} s."
    return "\n".join(lines) + "\n\n" + tables + "\n"


def collection_shape_table() -> str:
    """The collection shapes timed in one run (``learner_speed_old_vs_new.jsonl``, the rows
    without a ``pair``, in the order they ran): collection and update time per update."""
    rows = _jsonl("learner_speed_old_vs_new.jsonl")
    lines = [
        "| run | task | learner, collection | envs | collection s | update s | frames/s |",
        "|---|---|---|---|---|---|---|",
    ]
    run, seen = 1, set()
    for r in rows:
        if r.get("pair") is None:
            if (r["task"], r["label"]) in seen:  # a shape timed again: the next run began
                run, seen = run + 1, set()
            seen.add((r["task"], r["label"]))
            lines.append(
                f"| {run} | {r['task']} | {r['label']} | {r['num_envs']} | {r['collect_s']:.1f} | "
                f"{r['update_s']:.1f} | {r['frames_per_s']:,.0f} |"
            )
    return "\n".join(lines) + "\n"


PHASE_STATISTICS = {"policy_std": "σ", "value_loss": "value loss", "entropy": "entropy", "policy_loss": "policy loss"}
"""The per-update statistics whose phase cycle the table below reads, and their column names."""

PHASES = 8
"""Updates per PointTSP horizon with 256 envs × 250 steps (2 000 / 250): the period of a phase cycle."""


def phase_cycle_table() -> str:
    """Whether the logged statistics of the PointTSP flat runs of the reference learner's study
    cycle with the phase of the horizon: per run, the share of each statistic's detrended variance
    that ``update mod 8`` explains (``cycle_share``), beside what chance gives for that many updates."""
    lines = [
        "| run | seed | collection | updates | "
        + " | ".join(PHASE_STATISTICS.values())
        + " | by chance: mean / 95th percentile |",
        "|---" * (5 + len(PHASE_STATISTICS)) + "|",
    ]
    for log in sorted((RESULTS / "study_runs" / "reference" / "PointTSP").glob("*/seed*/progress.csv")):
        rows = _csv(log)
        if len(rows) < 2 * PHASES:  # two cycles at least
            continue
        config = json.loads((log.parent / "config.json").read_text())["config"]
        envs_, steps = config["num_envs"], config["steps_per_update"] // config["num_envs"]
        if steps >= config["time_limit"]:  # nothing to stagger (rl.training.staggered_starts)
            starts = "whole episodes"
        else:
            starts = "staggered" if config["stagger_starts"] else "reset together"
        shares = [f"{cycle_share([float(r[k]) for r in rows], PHASES):.2f}" for k in PHASE_STATISTICS]
        # White noise: the share of the n - 2 detrended degrees of freedom that the phase means take
        # is Beta((PHASES - 1)/2, (n - 2 - (PHASES - 1))/2) (a simulation of cycle_share agrees to 0.01).
        chance = scipy.stats.beta((PHASES - 1) / 2, (len(rows) - 2 - (PHASES - 1)) / 2)
        collection = f"{envs_} × {steps:,}".replace(",", " ") + f", {starts}"
        lines.append(
            f"| {log.parent.parent.name} | {log.parent.name.removeprefix('seed')} | {collection} | {len(rows)} | "
            f"{' | '.join(shares)} | {chance.mean():.2f} / {chance.ppf(0.95):.2f} |"
        )
    return "\n".join(lines) + "\n"


def learner_speed_table() -> str:
    """The old learner against the new, timed alternately (``learner_speed_old_vs_new.jsonl``, the
    rows with a ``pair``): new / old per pair and task, frames/s, collection and update time, and
    per task the median of each ratio over its pairs (the figure the issue's 10 % limit is read
    against: one pair's ratio moves with the shared machine's load)."""
    rows = _jsonl("learner_speed_old_vs_new.jsonl")
    rows = [r for r in rows if r.get("pair") is not None]
    lines = [
        "| task | pair | old frames/s | new frames/s | new / old frames/s | new / old collection time | "
        "new / old update time |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in envs.TASKS:
        ratios = []
        for pair in sorted({r["pair"] for r in rows if r["task"] == task}):
            old, new = (
                next(r for r in rows if (r["task"], r["pair"]) == (task, pair) and r["label"].startswith(label))
                for label in ("old", "new")
            )
            ratios.append([new[k] / old[k] for k in ("frames_per_s", "collect_s", "update_s")])
            lines.append(
                f"| {task} | {pair} | {old['frames_per_s']:,.0f} | {new['frames_per_s']:,.0f} | "
                + " | ".join(f"{ratio:.2f}" for ratio in ratios[-1])
                + " |"
            )
        if len(ratios) > 1:
            medians = np.median(np.array(ratios), axis=0)
            lines.append(
                f"| {task} | median of {len(ratios)} | | | " + " | ".join(f"**{m:.2f}**" for m in medians) + " |"
            )
    return "\n".join(lines) + "\n"


def learner_ab_table() -> str:
    """The old learner against the new in one process, one update each in turn
    (``learner_ab.json``, ``benchmarks/learner_ab.py``): the medians over the timed turns."""
    report = _json("learner_ab.json")
    lines = [
        "| task | turns | old frames/s | new frames/s | new / old frames/s | old collection / update s |"
        " new collection / update s |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, row in report["results"].items():
        old, new = row["old"], row["new"]
        lines.append(
            f"| {task} | {len(new['turns'])} | {old['frames_per_s']:,.0f} | {new['frames_per_s']:,.0f} | "
            f"**{row['new_over_old_frames_per_s']:.2f}** | {old['collect_s']:.1f} / {old['update_s']:.1f} | "
            f"{new['collect_s']:.1f} / {new['update_s']:.1f} |"
        )
    return "\n".join(lines) + "\n"


EARLIER_FLAT = {
    "ppo-0.99-paper": "paper, SPEC §8 as it is",
    "ppo-0.99-paper-advnorm": "paper; + advantage normalisation",
    "ppo-0.99-paper-freeheads": "paper; + the small network's heads: linear mean, free log std",
    "ppo-0.99-paper-16x4000": "paper; + the reference's rollout: 16 envs × 4 000 steps per update",
    "ppo-0.99-paper-noentropy": "paper; − the entropy bonus: coefficient 0",
    "ppo-0.99-small": "small network, its day's settings: advantage normalisation, eps 1e-5, no value clipping",
    "ppo-vd-1-small": "small network; PPO-VD γ 1",
    "plan-following-small": "small network; goal-conditioned low level, the planner picks goals; no run folder was "
    "kept: unverifiable",
}
"""The earlier learner's PointTSP runs, in the table's order, and what each changed."""


def _earlier_sigma(method: str) -> str:
    """The policy's σ at a run's last logged update (the geometric mean over the two action
    dimensions, from the logged entropy, which the earlier learner summed over them)."""
    log = [r for r in _csv(RESULTS / "study_runs" / method / "progress.csv") if r.get("entropy") not in (None, "")]
    if not log:
        return "not logged"
    entropy = float(log[-1]["entropy"])
    sigma = float(np.exp(entropy / 2 - 0.5 * np.log(2 * np.pi * np.e)))
    if sigma >= 10:
        return f"≈ {sigma:.0f} (no cap)"
    return f"{sigma:.2f}" + (" (its cap, 1.001)" if sigma >= SIGMA_CAP - 0.002 else "")


def _frames_columns(rows: list[dict[str, str]]) -> list[str]:
    return sorted({r["frames"] for r in rows}, key=int)


def _cell(row: dict[str, str] | None) -> str:
    """A study point's mean return; ¹ marks one episode per map instead of the protocol's 5."""
    if row is None:
        return "—"
    return f"{float(row['eval_return_mean']):.2f}" + ("¹" if row.get("episodes") == "1" else "")


def earlier_flat_table() -> str:
    """The earlier learner's PointTSP runs (``learning_study.csv``, learner ``earlier``), with the
    policy's σ at each run's last logged update."""
    rows = [r for r in _study_rows("PointTSP") if r["learner"] == "earlier"]
    frames = _frames_columns(rows)
    lines = [
        "| run (network; what differs from the paper's learner) | "
        + " | ".join(f"{int(f) / 1e6:.2f} M" for f in frames)
        + " | policy std at the last update |",
        "|---" * (2 + len(frames)) + "|",
    ]
    for method, what in EARLIER_FLAT.items():
        points = {r["frames"]: r for r in rows if r["method"] == method}
        if points:
            cells = " | ".join(_cell(points.get(f)) for f in frames)
            sigma = "" if method.startswith("plan-following") else _earlier_sigma(method)
            lines.append(f"| {method} ({what}) | {cells} | {sigma} |")
    return "\n".join(lines) + "\n"


def earlier_hierarchy_table() -> str:
    """The earlier learner's TimedTSP runs of every method but plan-following
    (``learning_study_TimedTSP.csv``, learner ``earlier``)."""
    rows = [r for r in _study_rows("TimedTSP") if r["learner"] == "earlier" and r["method"] != "plan-following-small"]
    frames = _frames_columns(rows)
    last = frames[-1]
    lines = [
        "| method | learner, network | "
        + " | ".join(f"{int(f) / 1e6:.2f} M" for f in frames)
        + f" | episodes completed at {int(last) / 1e6:.2f} M |",
        "|---" * (3 + len(frames)) + "|",
    ]
    for method in dict.fromkeys(r["method"] for r in rows):
        points = {r["frames"]: r for r in rows if r["method"] == method}
        cells = " | ".join(_cell(points.get(f)) for f in frames)
        done = f"{float(points[last]['eval_success']) * 100:.1f} %" if last in points else "—"
        network = ", ".join(sorted({f"{r['learner']}, {r['network']}" for r in points.values()}))
        lines.append(f"| {method} | {network} | {cells} | {done} |")
    return "\n".join(lines) + "\n"


def plan_following_table() -> str:
    """The earlier learner's plan-following runs on each task against today's scripted controller
    (``scripted.json``)."""
    scripted = _json("scripted.json")["tasks"]
    lines = [
        "| task | learner, network | 1 M | 2 M | 5 M | last | episodes completed there | scripted controller | "
        "learned / scripted |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task in envs.TASKS:
        rows = sorted(
            (r for r in _study_rows(task) if r["method"] == "plan-following-small"), key=lambda r: int(r["frames"])
        )
        if not rows:
            continue
        # Each column's point is the first update boundary at or past its frame count.
        first = [_cell(next((r for r in rows if int(r["frames"]) >= f), None)) for f in (1e6, 2e6, 5e6)]
        last = rows[-1]
        ratio = float(last["eval_return_mean"]) / scripted[task]["return_mean"]
        lines.append(
            f"| {task} | {last['learner']}, {last['network']} | {' | '.join(first)} | "
            f"{_cell(last)} ({int(last['frames']) / 1e6:.2f} M) | "
            f"{float(last['eval_success']) * 100:.1f} % | {scripted[task]['return_mean']:.2f} | {ratio:.2f} |"
        )
    return "\n".join(lines) + "\n"


BLOCKS: dict[str, list[tuple[str, Callable[[], str]]]] = {
    "README.md": [("results table", headline_table), ("reference learner verdict", verdict)],
    "docs/studies.md": [
        ("reference learner study table", studies_table),
        ("ablation table", ablation_table),
        ("earlier flat PPO table", earlier_flat_table),
        ("earlier hierarchical table", earlier_hierarchy_table),
        ("plan-following table", plan_following_table),
    ],
    "docs/speed.md": [("env throughput table", throughput_table), ("sb3 table", sb3_table)],
    "docs/planners.md": [
        ("scripted controller table", scripted_table),
        ("best-known against bounds table", bounds_table),
        ("planner speed table", planners_table),
        ("TSPTW table", tsptw_table),
        ("bound speed table", bound_speed_table),
    ],
    "docs/training.md": [
        ("training speed table", training_table),
        ("training speed per method table", training_methods_table),
        ("collection shape table", collection_shape_table),
        ("phase cycle table", phase_cycle_table),
        ("learner speed table", learner_speed_table),
        ("learner A/B table", learner_ab_table),
    ],
    "docs/evaluation.md": [("evaluation speed table", evaluation_table)],
}
"""Every generated block: page (from the repository root) -> (block name, what writes it). A block
lies between ``<!-- NAME: benchmarks/readme_results.py -->`` and ``<!-- end of NAME -->``."""


def updated(page: str, text: str) -> str:
    """``text`` of ``page`` (a key of :data:`BLOCKS`) with every generated block made again."""
    for name, make in BLOCKS[page]:
        text = _between(text, f"<!-- {name}: benchmarks/readme_results.py -->", f"<!-- end of {name} -->", make())
    return text


def write_pages(root: Path = ROOT, pages: Iterable[str] = BLOCKS) -> list[Path]:
    """Write the generated blocks into ``pages`` under ``root``; returns the pages that changed."""
    changed = []
    for page in pages:
        path = root / page
        text = path.read_text()
        new = updated(page, text)
        if new != text:
            atomic_write(path, new)
            changed.append(path)
    return changed


def _between(text: str, start: str, end: str, table: str) -> str:
    head, found, rest = text.partition(start + "\n")
    _, found_end, tail = rest.partition(end)
    if not found or not found_end:
        raise ValueError(f"the page needs the markers {start!r} and {end!r}")
    return head + start + "\n" + table + end + tail


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write every generated block into its page")
    parser.add_argument("--check", action="store_true", help="exit 1 when a page's blocks are not the results'")
    args = parser.parse_args()
    if args.write:
        for path in write_pages():
            print(f"wrote {path.relative_to(ROOT)}")
    elif args.check:
        stale = [page for page in BLOCKS if updated(page, (ROOT / page).read_text()) != (ROOT / page).read_text()]
        if stale:
            raise SystemExit(
                f"stale generated blocks in {', '.join(stale)}: run python benchmarks/readme_results.py --write"
            )
    else:
        print(headline_table() + "\n" + studies_table(), end="")


if __name__ == "__main__":
    main()
