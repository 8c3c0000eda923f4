"""The evaluation report: tables and figures from everything in the store.

Thin I/O around pure functions: the store's episodes become [S, I, E] score arrays per
(method, task) (training seeds × instances × episodes), ``statistics`` turns them into numbers,
``figures`` into PNGs, and ``index.md`` puts them together. Every file is written atomically.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from combrl import envs
from combrl.envs._io import atomic_write

from . import statistics as stats
from .store import BestKnownStore, EpisodeRow

__all__ = ["ReportError", "ScoreTable", "collect_scores", "summarise", "write_report"]

VARIANCE_GAMMAS = (0.99, 0.9975, 1.0)


class ReportError(RuntimeError):
    """Nothing to report, or the store's data cannot make a report."""


@dataclasses.dataclass(frozen=True)
class ScoreTable:
    """The episodes of one method on one task as arrays [S, I, E]."""

    method: str
    task: str
    train_seeds: tuple[int, ...]
    instance_seeds: tuple[int, ...]
    returns: np.ndarray
    returns_099: np.ndarray
    success: np.ndarray
    entries: list
    """[S][I][E] tuples of entry steps."""
    new_best: int
    incomplete_instances: int = 0
    """Maps left out because not every training seed has the same episodes on them."""


def collect_scores(store: BestKnownStore) -> list[ScoreTable]:
    """Group the store's episodes by (method, task) into full [S, I, E] arrays.

    Only instances every training seed was evaluated on, and the episode indices every
    (seed, instance) has, are kept, so that the arrays are rectangular.
    """
    rows = store.episodes()
    if not rows:
        raise ReportError(f"the store {store.path} has no evaluation episodes: run 'combrl evaluate' first")
    groups: defaultdict[tuple[str, str], list[EpisodeRow]] = defaultdict(list)
    for row in rows:
        groups[(row.method, row.task)].append(row)
    tables: list[ScoreTable] = []
    for (method, task), group in sorted(groups.items()):
        # The episode axis runs over every evaluation (its seed) and episode index within it.
        by_key = {(r.train_seed, r.instance_seed, (r.eval_seed, r.episode)): r for r in group}
        train_seeds = sorted({r.train_seed for r in group})
        per_seed = [{r.instance_seed for r in group if r.train_seed == s} for s in train_seeds]
        instance_seeds = sorted(set.intersection(*per_seed))
        incomplete = len(set.union(*per_seed)) - len(instance_seeds)
        episode_sets = [
            {e for (s2, i2, e) in by_key if s2 == s and i2 == i} for s in train_seeds for i in instance_seeds
        ]
        episodes = sorted(set.intersection(*episode_sets))
        axes = (train_seeds, instance_seeds, episodes)
        tables.append(
            ScoreTable(
                method=method,
                task=task,
                train_seeds=tuple(train_seeds),
                instance_seeds=tuple(instance_seeds),
                returns=_score_array(by_key, axes, "episode_return"),
                returns_099=_score_array(by_key, axes, "return_099"),
                success=_score_array(by_key, axes, "success").astype(bool),
                entries=[[[by_key[(s, i, e)].entries for e in episodes] for i in instance_seeds] for s in train_seeds],
                new_best=sum(r.set_best for r in group),
                incomplete_instances=incomplete,
            )
        )
    return tables


def _score_array(
    by_key: dict[tuple[int, int, tuple[int, int]], EpisodeRow],
    axes: tuple[list[int], list[int], list[tuple[int, int]]],
    field: str,
) -> np.ndarray:
    """[S, I, E] float64 values of one EpisodeRow ``field`` over the (training seed, map, episode
    key) ``axes`` of one group of :func:`collect_scores`."""
    train_seeds, instance_seeds, episodes = axes
    shape = (len(train_seeds), len(instance_seeds), len(episodes))
    return np.array(
        [[[getattr(by_key[(s, i, e)], field) for e in episodes] for i in instance_seeds] for s in train_seeds],
        dtype=np.float64,
    ).reshape(shape)


def summarise(table: ScoreTable, store: BestKnownStore, *, n_boot: int = 2000, seed: int = 0) -> dict:
    """One row of the results table: normalised mean and IQM with 90 % CIs, raw returns, etc."""
    normalised, usable = _normalised(table, store)
    records = [store.get(table.task, s) for s in table.instance_seeds]
    bounds = np.array([r.upper_bound if r is not None and r.upper_bound is not None else np.nan for r in records])
    row = {
        "method": table.method,
        "task": table.task,
        "seeds": len(table.train_seeds),
        "instances": len(table.instance_seeds),
        "episodes": int(table.returns.shape[2]),
        "return_mean": float(table.returns.mean()),
        "return_099_mean": float(table.returns_099.mean()),
        "success_rate": stats.success_rate(table.success),
        "new_best": table.new_best,
        "instances_without_positive_best": int((~usable).sum()),
        "normalised_instances": int(usable.sum()),
        "instances_incomplete": table.incomplete_instances,
    }
    if normalised is not None:
        if normalised.max() > 1 + 1e-9:
            raise ReportError(
                f"{table.method} on {table.task}: a return exceeds its instance's best-known score; "
                "the store was not updated with every evaluation"
            )
        for name, fn in (("mean", stats.mean), ("iqm", stats.iqm)):
            ci = stats.bootstrap_ci(normalised, fn, n_boot=n_boot, rng=seed)
            row[f"normalised_{name}"] = ci.point
            row[f"normalised_{name}_ci"] = [ci.low, ci.high]
    has_bound = np.isfinite(bounds) & (bounds > 0)
    if has_bound.all():
        row["fraction_of_bound"] = stats.fraction_of_bound(table.returns, bounds)
    return row


def _fmt(row: dict, key: str) -> str:
    if key not in row:
        return "—"
    ci = row.get(f"{key}_ci")
    value = f"{row[key]:.3f}"
    return f"{value} [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else value


_COLUMNS = [
    ("method", "method"),
    ("task", "task"),
    ("normalised_iqm", "normalised IQM [90 % CI]"),
    ("normalised_mean", "normalised mean [90 % CI]"),
    ("return_mean", "return (γ = 1)"),
    ("return_099_mean", "return (γ = 0.99)"),
    ("success_rate", "success"),
    ("fraction_of_bound", "return / upper bound"),
    ("new_best", "episodes that set a new best"),
    ("seeds", "seeds"),
    ("instances", "maps"),
    ("episodes", "episodes per map"),
]


_TEXT_COLUMNS = ("method", "task", "seeds", "instances", "episodes", "new_best")
"""Columns shown as they are; the others are figures (:func:`_fmt`)."""


def _row_cells(row: dict) -> list[str]:
    """One row of the table of every figure per method and task, as cell texts (:data:`_COLUMNS`)."""
    return [str(row.get(key, "—")) if key in _TEXT_COLUMNS else _fmt(row, key) for key, _ in _COLUMNS]


def markdown_table(rows: list[dict]) -> str:
    head = "| " + " | ".join(label for _, label in _COLUMNS) + " |"
    rule = "|" + "---|" * len(_COLUMNS)
    body = ["| " + " | ".join(_row_cells(row)) + " |" for row in rows]
    return "\n".join([head, rule, *body])


_LATEX_SPECIAL = {c: "\\" + c for c in "&%$#_{}"} | {
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "\\": r"\textbackslash{}",
}


def latex_escape(text: str) -> str:
    """``text`` safe in a LaTeX table cell (its special characters escaped; γ, ×, − kept as UTF-8)."""
    return "".join(_LATEX_SPECIAL.get(c, c) for c in text)


def _booktabs(header: list[str], body: list[list[str]], align: str) -> str:
    lines = [rf"\begin{{tabular}}{{{align}}}", r"\toprule", " & ".join(map(latex_escape, header)) + r" \\", r"\midrule"]
    lines += [" & ".join(map(latex_escape, row)) + r" \\" for row in body]
    return "\n".join([*lines, r"\bottomrule", r"\end{tabular}"])


def latex_tables(rows: list[dict]) -> str:
    """The report's tables for a paper (booktabs; ``\\usepackage{booktabs}``): methods × tasks
    normalised IQM [90 % CI], raw return at γ_eval 1 / 0.99 and success, then every figure per
    method and task."""
    tasks, tables = _pivots(rows)
    out = []
    for title, body in tables:
        out += [f"% {title}", _booktabs(["method", *tasks], body, "l" + "r" * len(tasks)), ""]
    out += [
        "% Every figure per method and task",
        _booktabs(
            [label for _, label in _COLUMNS], [_row_cells(row) for row in rows], "ll" + "r" * (len(_COLUMNS) - 2)
        ),
    ]
    return "\n".join(out) + "\n"


_PIVOTS: tuple[tuple[str, Callable[[dict[str, Any]], str]], ...] = (
    ("Normalised return, IQM [90 % CI]", lambda r: _fmt(r, "normalised_iqm")),
    (
        "Raw return, γ_eval = 1 / γ_eval = 0.99 (the paper's Table 1)",
        lambda r: f"{r['return_mean']:.2f} / {r['return_099_mean']:.3f}",
    ),
    ("Success rate", lambda r: f"{r['success_rate']:.2f}"),
)
"""The methods × tasks tables: (title, one cell from a row of :func:`summarise`)."""


def _pivots(rows: list[dict]) -> tuple[list[str], list[tuple[str, list[list[str]]]]]:
    """(tasks, [(title, [[method, cell per task] per method]) per table of :data:`_PIVOTS`])."""
    tasks = sorted({r["task"] for r in rows})
    methods = sorted({r["method"] for r in rows})
    cell = {(r["method"], r["task"]): r for r in rows}
    tables = [
        (title, [[m, *(render(cell[(m, t)]) if (m, t) in cell else "—" for t in tasks)] for m in methods])
        for title, render in _PIVOTS
    ]
    return tasks, tables


def pivot_tables(rows: list[dict]) -> str:
    """Methods × tasks: normalised IQM with CI, then the paper's Table 1 (raw return at γ_eval
    1 and 0.99), then success rates."""
    tasks, tables = _pivots(rows)
    out = []
    for title, body in tables:
        out += [f"**{title}**", "", "| method | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
        out += ["| " + " | ".join(cells) + " |" for cells in body] + [""]
    return "\n".join(out)


def coverage_notes(rows: list[dict]) -> list[str]:
    """What every row was computed on, and each map left out with the reason (Markdown lines)."""
    lines = []
    for r in rows:
        parts = [f"{r['seeds']} training seed(s) × {r['instances']} maps × {r['episodes']} episodes"]
        if r["normalised_instances"] != r["instances"]:
            parts.append(
                f"normalised scores on {r['normalised_instances']} of the {r['instances']} maps: "
                f"{r['instances_without_positive_best']} have no positive best-known score "
                "(a return cannot be divided by it)"
            )
        if r["instances_incomplete"]:
            parts.append(
                f"{r['instances_incomplete']} more maps left out because not every training seed was evaluated on them"
            )
        lines.append(f"- {r['method']} on {r['task']}: " + "; ".join(parts))
    return lines


def improvement_table(
    tables: list[ScoreTable], store: BestKnownStore, *, seed: int = 0, baseline: str | None = None
) -> str:
    """P(method > baseline) per task with 90 % CIs: every method against the task's strongest
    method (the highest mean return) and against ``baseline`` if it is named and there, methods
    in the order of their mean return; only pairs evaluated on the same maps. A pair resting on a
    single training seed says so (its interval is over maps and episodes only)."""
    lines = ["| task | method | against | P(method > against) [90 % CI] | seeds |", "|---|---|---|---|---|"]
    for task in sorted({t.task for t in tables}):
        group = sorted((t for t in tables if t.task == task), key=lambda t: -float(t.returns.mean()))
        against = [group[0]] + [t for t in group[1:] if t.method == baseline]
        for ref in against:
            role = "strongest" if ref is group[0] else "chosen baseline"
            for other in group:
                if other is ref or other.instance_seeds != ref.instance_seeds:
                    continue
                ci = stats.probability_of_improvement_ci(other.returns, ref.returns, n_boot=1000, rng=seed)
                seeds = min(len(other.train_seeds), len(ref.train_seeds))
                note = "1 seed: CI over maps and episodes only" if seeds == 1 else str(seeds)
                lines.append(
                    f"| {task} | {other.method} | {ref.method} ({role}) | "
                    f"{ci.point:.3f} [{ci.low:.3f}, {ci.high:.3f}] | {note} |"
                )
    return "\n".join(lines) if len(lines) > 2 else ""


def _csv_text(rows: list[dict]) -> str:
    keys = [k for k, _ in _COLUMNS]
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(keys + ["normalised_iqm_low", "normalised_iqm_high"])
    for row in rows:
        ci = row.get("normalised_iqm_ci", [None, None])
        writer.writerow([row.get(k, "") for k in keys] + list(ci))
    return out.getvalue()


def _visit_times(table: ScoreTable, n_zones: int) -> np.ndarray:
    """[episodes, n_zones] step of the i-th zone entry (nan if never reached)."""
    flat = [e for seed in table.entries for inst in seed for e in inst]
    out = np.full((len(flat), n_zones), np.nan)
    for k, entries in enumerate(flat):
        entries = entries[:n_zones]
        out[k, : len(entries)] = entries
    return out


def _path_map(traces: list[EpisodeRow]) -> int | None:
    """The map to draw paths on: the one with recorded paths of the most methods (the lowest seed of those)."""
    methods: defaultdict[int, set[str]] = defaultdict(set)
    for row in traces:
        if row.path is not None:
            methods[row.instance_seed].add(row.method)
    return min(methods, key=lambda seed: (-len(methods[seed]), seed)) if methods else None


def _trajectories(traces: list[EpisodeRow], seed: int) -> dict[str, np.ndarray]:
    """Each method's first recorded path on map ``seed`` (its lowest training seed, evaluation
    seed and episode), as recorded when it was evaluated."""
    paths: dict[str, np.ndarray] = {}
    for row in traces:  # in key order: a method's first path comes first
        if row.instance_seed == seed and row.path is not None and row.method not in paths:
            paths[row.method] = row.path
    return paths


def _return_variance(traces: list[EpisodeRow]) -> tuple[dict[float, np.ndarray], int, int] | None:
    """Variance of the truncated return vs the horizon under the random policy, from its recorded
    rewards: over the episodes from each map's start, averaged over the maps with two or more (an
    estimate of the variance from one start, as the paper draws it, on every map it played). With
    the maps and episodes it used; None if no map has two random-policy episodes."""
    by_map: defaultdict[tuple[int, int, int], list[np.ndarray]] = defaultdict(list)
    for row in traces:
        if row.method == "random" and row.rewards is not None:
            by_map[(row.instance_seed, row.train_seed, row.eval_seed)].append(row.rewards)
    groups = [rewards for rewards in by_map.values() if len(rewards) >= 2]
    if not groups:
        return None
    horizon = max(len(r) for rewards in groups for r in rewards)
    per_map = []
    for rewards in groups:
        padded = np.zeros((len(rewards), horizon))
        for k, r in enumerate(rewards):
            padded[k, : len(r)] = r  # an episode that ended early earns nothing after its end
        per_map.append(stats.return_variance_vs_horizon(padded, VARIANCE_GAMMAS))
    mean = {gamma: np.mean([v[gamma] for v in per_map], axis=0) for gamma in VARIANCE_GAMMAS}
    return mean, len(groups), sum(len(rewards) for rewards in groups)


COMPARE = ("paper", "studies", "none")
"""What a report can show beside the store's methods: ``paper`` (its reported means, Table 1)."""


def _normalised(table: ScoreTable, store: BestKnownStore) -> tuple[np.ndarray | None, np.ndarray]:
    """[S, I', E] returns / best-known on the maps with a positive best-known score (None if there
    are none), and which of the table's maps those are."""
    return _normalise(store, table.task, table.instance_seeds, table.returns)


def _normalise(
    store: BestKnownStore, task: str, instance_seeds: Sequence[int], returns: np.ndarray
) -> tuple[np.ndarray | None, np.ndarray]:
    """``returns`` [S, I, E] over ``instance_seeds`` divided by the store's best-known scores, on
    the maps that have a positive one (None if none has), and the mask of those maps."""
    best = store.best_returns(task, instance_seeds)
    usable = np.isfinite(best) & (best > 0)
    return (stats.normalise(returns[:, usable], best[usable]) if usable.any() else None), usable


def pooled_normalised(tables: list[ScoreTable], store: BestKnownStore) -> dict[str, tuple[np.ndarray, str]]:
    """Each method's normalised scores over all its tasks (maps of every task side by side, as
    rliable pools tasks), with what they cover; a method whose tasks differ in seeds or episodes
    per map is shown per task instead."""
    by_method: defaultdict[str, list[tuple[str, np.ndarray]]] = defaultdict(list)
    for table in tables:
        scores, _ = _normalised(table, store)
        if scores is not None:
            by_method[table.method].append((table.task, scores))
    pooled: dict[str, tuple[np.ndarray, str]] = {}
    for method, parts in by_method.items():
        shapes = {(s.shape[0], s.shape[2]) for _, s in parts}
        if len(shapes) == 1:
            x = np.concatenate([s for _, s in parts], axis=1)
            pooled[method] = (x, f"{', '.join(t for t, _ in parts)} ({x.shape[0]} seeds × {x.shape[1]} maps)")
        else:
            for task, s in parts:
                pooled[f"{method} ({task})"] = (s, f"{task} ({s.shape[0]} seeds × {s.shape[1]} maps)")
    return pooled


_METRICS = {"IQM": stats.iqm, "mean": stats.mean, "median": stats.median, "optimality gap": stats.optimality_gap}


def aggregate_metrics(pooled: dict[str, tuple[np.ndarray, str]], n_boot: int = 2000) -> dict[str, dict]:
    """``result[metric][method]``: the Interval of each of rliable's four aggregate metrics."""
    return {
        metric: {method: stats.bootstrap_ci(x, fn, n_boot=n_boot, rng=0) for method, (x, _) in pooled.items()}
        for metric, fn in _METRICS.items()
    }


def _fraction_above(tau: float) -> Callable[[np.ndarray], float]:
    """The statistic "fraction of runs above ``tau``" (what a profile's band is bootstrapped for)."""

    def fraction(a: np.ndarray) -> float:
        return float((a > tau).mean())

    return fraction


def performance_profiles(pooled: dict[str, tuple[np.ndarray, str]], n_boot: int = 200) -> dict[str, tuple]:
    """``result[method]``: (fraction above τ, low, high) at each of the profile's thresholds."""
    from .figures import PROFILE_THRESHOLDS

    profiles = {}
    for method, (x, _) in pooled.items():
        bands = [stats.bootstrap_ci(x, _fraction_above(tau), n_boot=n_boot, rng=0) for tau in PROFILE_THRESHOLDS]
        profiles[method] = (
            stats.performance_profile(x, PROFILE_THRESHOLDS),
            np.array([b.low for b in bands]),
            np.array([b.high for b in bands]),
        )
    return profiles


def reference_table(rows: list[dict], task: str, compare: tuple[str, ...], store: BestKnownStore | None = None) -> str:
    """Markdown: the store's methods on ``task`` beside the reference rows, by mean return. A paper
    row is labelled with its provenance and holds a mean only; a study point has its episodes, so
    its normalised IQM (against ``store``'s best-known scores) is shown with its 90 % CI, as the
    store's methods' is in the results table."""
    from .published import paper_scores, study_scores

    entries = [
        (
            r["return_mean"],
            r["method"],
            f"this store ({r['seeds']} seeds × {r['instances']} maps × {r['episodes']} episodes)",
        )  # noqa: E501
        for r in rows
        if r["task"] == task
    ]
    if "paper" in compare:
        entries += [(s.mean_return, f"{s.name} ({s.method})", s.provenance) for s in paper_scores(task)]
    if "studies" in compare:
        for point in study_scores(task):
            what = f"{point.provenance}: {point.returns.shape[1]} maps × {point.returns.shape[2]} episodes"
            if store is not None:
                normalised, _ = _normalise(store, task, point.instance_seeds, point.returns)
                if normalised is not None:
                    ci = stats.bootstrap_ci(normalised, stats.iqm, n_boot=2000, rng=0)
                    what += f"; normalised IQM {ci.point:.3f} [{ci.low:.3f}, {ci.high:.3f}]"
            entries.append((float(point.returns.mean()), point.method, what))
    lines = ["| method | mean return | what it is |", "|---|---|---|"]
    lines += [f"| {method} | {mean:.2f} | {what} |" for mean, method, what in sorted(entries, key=lambda e: -e[0])]
    return "\n".join(lines)


def write_report(
    store: BestKnownStore,
    out: str | Path,
    *,
    runs: str | Path | None = None,
    progress: bool = False,
    compare: tuple[str, ...] = ("paper", "studies"),
    baseline: str | None = None,
    layout: str | None = None,
) -> Path:
    """Write ``out/index.md`` with the tables (also as CSV and JSON) and the figures.

    The report reads the store and runs nothing: the trajectories and the random policy's return
    variance come from what each evaluation recorded of its episodes (``BestKnownStore.traces``).
    ``runs``: a folder of training runs, for learning curves. ``progress`` shows a bar of the
    tasks whose figures are drawn, on a terminal. ``compare``: reference rows shown beside the
    store's methods (:data:`COMPARE`; ``()`` or ``("none",)``: none). They are never stored, so
    they set no best-known score. ``baseline``: a method the probability-of-improvement table
    compares every method with, beside the strongest one. ``layout``: draw every figure for a
    paper's ``one-column`` or ``two-column`` width (:data:`figures.LAYOUT_WIDTHS`), or at its own
    size (``None``)."""
    from . import figures

    with figures.layout(layout):
        return _write_report(store, out, runs=runs, progress=progress, compare=compare, baseline=baseline)


def _write_report(
    store: BestKnownStore,
    out: str | Path,
    *,
    runs: str | Path | None,
    progress: bool,
    compare: tuple[str, ...],
    baseline: str | None,
) -> Path:
    unknown = set(compare) - set(COMPARE)
    if unknown:
        raise ReportError(f"unknown --compare {sorted(unknown)[0]!r}; choose from {', '.join(COMPARE)}")
    compare = tuple(c for c in compare if c != "none")
    import sys

    from tqdm import tqdm

    from . import figures

    out = Path(out)
    tables = collect_scores(store)
    rows = [summarise(t, store) for t in tables]
    atomic_write(out / "results.md", markdown_table(rows) + "\n")
    atomic_write(out / "results.csv", _csv_text(rows))
    atomic_write(out / "results.json", json.dumps(rows, indent=1))
    atomic_write(out / "results.tex", latex_tables(rows))

    fig_dir = out / "figures"
    # (caption, figure file, lines under it: what a figure of scores was computed on)
    made: list[tuple[str, Path, list[str]]] = []
    intervals: defaultdict[str, dict[str, stats.Interval]] = defaultdict(dict)
    for row in rows:
        if "normalised_iqm" in row:
            lo, hi = row["normalised_iqm_ci"]
            intervals[row["method"]][row["task"]] = stats.Interval(row["normalised_iqm"], lo, hi, 0.90)
    if intervals:
        made.append(
            (
                "Normalised return (IQM, 90 % CI) per method and task",
                figures.plot_normalised_returns(dict(intervals), fig_dir / "normalised_returns.png"),
                coverage_notes([r for r in rows if "normalised_iqm" in r]),
            )
        )
        pooled = pooled_normalised(tables, store)
        metrics = aggregate_metrics(pooled)
        made.append(
            (
                "Aggregate metrics of the normalised return (IQM, mean, median, optimality gap; 90 % CIs)",
                figures.plot_aggregate_metrics(metrics, fig_dir / "aggregate_metrics.png"),
                [f"{name}: every episode of {what}" for name, (_, what) in pooled.items()],
            )
        )
        made.append(
            (
                "Performance profile: the fraction of episodes above each normalised return",
                figures.plot_performance_profile(performance_profiles(pooled), fig_dir / "performance_profile.png"),
                [],
            )
        )
    for task in tqdm(
        sorted({t.task for t in tables}),
        desc="report: figures",
        unit="task",
        leave=False,
        disable=not (progress and sys.stderr.isatty()),
    ):
        task_tables = [t for t in tables if t.task == task]
        n = envs.task_spec(task).n_zones
        times = {t.method: _visit_times(t, n) for t in task_tables}
        made.append(
            (
                f"{task}: cumulative time to visit i zones",
                figures.plot_cumulative_visit_times(times, fig_dir / f"{task.lower()}_visit_times.png", n_zones=n),
                coverage_notes([r for r in rows if r["task"] == task]),
            )
        )
        traces = store.traces(task)
        seed = _path_map(traces)
        if seed is not None:
            made.append(
                (
                    f"{task}: trajectories on map {seed} (each method's first episode there, recorded when it was "
                    "evaluated)",
                    figures.plot_trajectories(
                        envs.make_instance(task, seed),
                        _trajectories(traces, seed),
                        fig_dir / f"{task.lower()}_trajectories.png",
                    ),
                    [],
                )
            )
        variance = _return_variance(traces)
        if variance is not None:
            by_gamma, maps, episodes = variance
            made.append(
                (
                    f"{task}: variance of the return vs horizon (the random policy: over the episodes from each "
                    f"map's start, averaged over {maps} maps; {episodes} episodes)",
                    figures.plot_return_variance(
                        by_gamma,
                        fig_dir / f"{task.lower()}_return_variance.png",
                        over=f"random policy: variance over each map's episodes, mean over {maps} maps",
                    ),
                    [],
                )
            )
    curves_by_task, skipped_runs = _learning_curves(Path(runs)) if runs is not None else ({}, [])
    eval_curves, _ = _learning_curves(Path(runs), "eval_return_mean") if runs is not None else ({}, [])
    for task, curves in eval_curves.items():  # first: the return on the evaluation maps
        name = "eval_learning_curves.png" if task is None else f"{task.lower()}_eval_learning_curves.png"
        made.append(
            (
                f"Learning curves on the evaluation maps{'' if task is None else ' of ' + task} (mean and band "
                "over seeds; one episode on each of the first maps per point)",
                figures.plot_learning_curves(curves, fig_dir / name, ylabel="return on the evaluation maps"),
                [],
            )
        )
    for task, curves in curves_by_task.items():  # task None: run folders that do not say
        made.append(
            (
                f"Learning curves{'' if task is None else ' on ' + task}: training return (mean and band over seeds)",
                figures.plot_learning_curves(
                    curves, fig_dir / ("learning_curves.png" if task is None else f"{task.lower()}_learning_curves.png")
                ),
                [],
            )
        )

    total_new = sum(t.new_best for t in tables)
    total_eps = sum(t.returns.size for t in tables)
    lines = [
        "# combrl evaluation report",
        "",
        f"From `{store.path}`: {total_eps} evaluation episodes of {len({t.method for t in tables})} "
        f"method(s); **{total_new} of all recorded episodes set a new best-known score** when they "
        "were recorded. Normalised return = return / best-known return of its instance (the best "
        "ever recorded, so it never exceeds 1); confidence intervals resample training seeds and "
        "instances within seeds (2000 bootstrap samples).",
        "",
        "Tables: [Markdown](results.md) · [CSV](results.csv) · [JSON](results.json) · "
        "[LaTeX, booktabs](results.tex); every figure also as PDF and SVG beside its PNG",
        "",
        pivot_tables(rows),
        "**What each row was computed on**",
        "",
        *coverage_notes(rows),
        "",
        "**All figures per method and task**",
        "",
        markdown_table(rows),
        "",
    ]
    if compare:
        lines += [
            "**Beside reference scores** (not runs in this store, and never recorded in it: the paper's "
            "reported means, with far more frames, and this toolkit's study points, every episode on the "
            "same evaluation maps; raw undiscounted return)",
            "",
        ]
        for task in sorted({r["task"] for r in rows}):
            lines += [f"*{task}*", "", reference_table(rows, task, compare, store), ""]
    improvements = improvement_table(tables, store, baseline=baseline)
    if improvements:
        lines += [
            "**Probability of improvement** over the strongest method of each task"
            + (f" and over {baseline}" if baseline else "")
            + " (per map, over seeds and episodes; rliable's definition)",
            "",
            improvements,
            "",
        ]
    if not curves_by_task:
        lines += ["No training runs were found, so there are no learning curves yet.", ""]
    if skipped_runs:
        lines += [
            f"**Warning: {len(skipped_runs)} training run folder(s) skipped** (their learning curves are missing):",
            "",
            *[f"- {reason}" for reason in skipped_runs],
            "",
        ]
    for caption, path, notes in made:
        rel = path.relative_to(out)
        lines += [f"## {caption}", "", f"![{caption}]({rel.as_posix()})", ""]
        if notes:  # beside a figure of scores: the seeds, maps and episodes behind it, what was left out
            lines += ["Computed on:", "", *notes, ""]
    return atomic_write(out / "index.md", "\n".join(lines))


Curves = dict[str, list[tuple[np.ndarray, np.ndarray]]]


def _learning_curves(runs: Path, column: str = "episode_return_mean") -> tuple[dict[str | None, Curves], list[str]]:
    """({task or None: {method: [(frames, values) per seed]}}, skipped) of one logged ``column``:
    the training return, or ``eval_return_mean`` (the return on the first evaluation maps, which
    runs log when asked: a run without it is left out of those curves without a warning).

    Grids (a folder with ``grid.json``: ``runs`` itself or one below it) give one set of curves
    per task, each trial's method as the store names it. Other runs are
    ``runs/<method>/<seed>/progress.csv`` (several seeds) or ``runs/<method>/progress.csv`` (one),
    under task None. A run folder whose log cannot be read, or whose frames do not increase (a
    run logged twice), is skipped, with the reason in ``skipped``: one bad folder must not cost
    the report."""
    from .figures import read_training_csv
    from .grid import SPEC_FILE, grid_runs

    grids = [runs] if (runs / SPEC_FILE).exists() else sorted(p.parent for p in runs.glob(f"*/{SPEC_FILE}"))
    found: list[tuple[Path, str | None, str]] = []
    for grid in grids:
        found += [(run / "progress.csv", task, method) for run, task, method in grid_runs(grid)]
    if runs not in grids:
        others = [p for p in sorted(runs.glob("*/*/progress.csv")) if p.parent.parent not in grids]
        found += [(p, None, p.parent.parent.name) for p in others]
        found += [(p, None, p.parent.name) for p in sorted(runs.glob("*/progress.csv")) if p.parent not in grids]
    curves: dict[str | None, defaultdict[str, list[tuple[np.ndarray, np.ndarray]]]] = {}
    skipped: list[str] = []
    for csv_path, task, method in found:
        try:
            frames, returns = read_training_csv(csv_path, y=column)
        except (ValueError, OSError, UnicodeDecodeError) as error:
            if column != "episode_return_mean" and f"no column {column!r}" in str(error):
                continue  # a run that did not log evaluation-map returns
            skipped.append(f"{csv_path.parent}: {str(error).splitlines()[0]}")
            continue
        if frames.size == 0 and column != "episode_return_mean":
            continue
        if frames.size == 0:  # a run too young to have finished an episode has no curve yet
            skipped.append(f"{csv_path.parent}: no episode has ended yet (no return logged)")
            continue
        if frames.size > 1 and not np.all(np.diff(frames) > 0):
            at = int(np.flatnonzero(np.diff(frames) <= 0)[0]) + 1
            skipped.append(
                f"{csv_path.parent}: its frames do not increase (point {at}: {frames[at]:.0f} after "
                f"{frames[at - 1]:.0f}); two runs logged into one folder?"
            )
            continue
        curves.setdefault(task, defaultdict(list))[method].append((frames, returns))
    return {task: dict(by_method) for task, by_method in curves.items()}, skipped
