"""The README's headline results table, made from the committed results files (never typed in).

Per task: the shipped best-known scores and certified bounds (``evaluation/data/best_known.json.gz``,
means over the 100 evaluation maps), the paper's best reported learned method
(``evaluation/data/paper_scores.json``) and the best learned point of this toolkit's studies
(``benchmarks/results/learning_study*.csv``). ``--write`` puts it into README.md between its markers;
the test suite fails when the README's copy differs from what this prints.

    python benchmarks/readme_results.py --write README.md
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


def _study_rows(task: str) -> list[dict[str, str]]:
    path = RESULTS / ("learning_study.csv" if task == "PointTSP" else f"learning_study_{task}.csv")
    if not path.exists():
        return []
    with path.open() as handle:
        return list(csv.DictReader(handle))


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


def with_table(readme: str) -> str:
    """``readme`` with the text between the markers replaced by today's table."""
    head, found, rest = readme.partition(START + "\n")
    _, found_end, tail = rest.partition(END)
    if not found or not found_end:
        raise ValueError(f"README.md needs the markers {START!r} and {END!r}")
    return head + START + "\n" + headline_table() + END + tail


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", type=Path, help="put the table into this README")
    args = parser.parse_args()
    if args.write is None:
        print(headline_table(), end="")
    else:
        atomic_write(args.write, with_table(args.write.read_text()))


if __name__ == "__main__":
    main()
