"""The README's headline results table, made from the committed results files (never typed in).

Per task: the shipped best-known scores and certified bounds (``evaluation/data/best_known.json.gz``,
means over the 100 evaluation maps), the paper's best reported learned method
(``evaluation/data/paper_scores.json``) and the best learned point of this toolkit's studies
(``benchmarks/results/learning_study*.csv``). ``--write`` puts it into README.md between its markers;
the test suite fails when the README's copy differs from what this prints.

    python benchmarks/readme_results.py --write README.md --write-studies docs/studies.md --write-speed docs/speed.md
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
                f"{int(study['frames']) / 1e6:.1f} M frames, {learner} learner)"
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


def _between(text: str, start: str, end: str, table: str) -> str:
    head, found, rest = text.partition(start + "\n")
    _, found_end, tail = rest.partition(end)
    if not found or not found_end:
        raise ValueError(f"the page needs the markers {start!r} and {end!r}")
    return head + start + "\n" + table + end + tail


def with_table(readme: str) -> str:
    """``readme`` with the text between the markers replaced by today's table."""
    return _between(readme, START, END, headline_table())


def with_studies_table(page: str) -> str:
    """``docs/studies.md`` with its table of the reference learner's points brought up to date."""
    return _between(page, STUDY_START, STUDY_END, studies_table())


def with_sb3_table(page: str) -> str:
    """``docs/speed.md`` with the SB3 benchmark's table from its JSON."""
    return _between(page, SB3_START, SB3_END, sb3_table())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", type=Path, help="put the table into this README")
    parser.add_argument("--write-studies", type=Path, help="put the study table into this page (docs/studies.md)")
    parser.add_argument("--write-speed", type=Path, help="put the SB3 benchmark's table into this page (docs/speed.md)")
    args = parser.parse_args()
    if args.write is None and args.write_studies is None and args.write_speed is None:
        print(headline_table() + "\n" + studies_table(), end="")
    if args.write is not None:
        atomic_write(args.write, with_table(args.write.read_text()))
    if args.write_studies is not None:
        atomic_write(args.write_studies, with_studies_table(args.write_studies.read_text()))
    if args.write_speed is not None:
        atomic_write(args.write_speed, with_sb3_table(args.write_speed.read_text()))


if __name__ == "__main__":
    main()
