"""Recompute the certified upper bound of every shipped reference with today's bound, and write the
reference table again (every episode re-played first).

    python benchmarks/recompute_bounds.py --work results/bounds.json

A store keeps the smallest bound it was ever given, so a bound made sound at some cost in
tightness (issue 26: the origin's swing about the centre of mass) cannot reach the table through
a store that holds the earlier one: this script writes it from a fresh store. Bounds computed so
far are kept in ``--work`` as they come, so an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from combrl import envs
from combrl.envs._io import atomic_write
from combrl.evaluation import BestKnownStore
from combrl.evaluation.references import REFERENCES_FILE, load_reference_rows, shipped_references, write_references
from combrl.planners.robot.tasks import upper_bound


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("results/bounds.json"))
    parser.add_argument("--out", type=Path, default=REFERENCES_FILE)
    args = parser.parse_args()
    shipped = shipped_references()
    done: dict[str, float] = json.loads(args.work.read_text()) if args.work.exists() else {}
    args.work.parent.mkdir(parents=True, exist_ok=True)
    began = time.perf_counter()
    for r in shipped:
        key = f"{r['task']} {r['instance_seed']}"
        if key not in done:
            done[key] = float(upper_bound(envs.make_instance(r["task"], r["instance_seed"]))[0])
            atomic_write(args.work, json.dumps(done, indent=0))
    rows = [{**r, "upper_bound": done[f"{r['task']} {r['instance_seed']}"]} for r in shipped]
    for r in rows:
        if r["best_return"] > r["upper_bound"] + 1e-9:
            raise SystemExit(f"{r['task']} map {r['instance_seed']}: best {r['best_return']} above its bound")
    table = args.work.with_suffix(".table.sqlite")
    table.unlink(missing_ok=True)
    with BestKnownStore(table) as store:
        load_reference_rows(store, rows, "recomputed-bounds")
        print(write_references(store, args.out))
    for task in envs.TASKS:
        old = np.array([r["upper_bound"] for r in shipped if r["task"] == task])
        new = np.array([r["upper_bound"] for r in rows if r["task"] == task])
        best = np.array([r["best_return"] for r in rows if r["task"] == task])
        print(
            f"{task}: mean bound {old.mean():.3f} -> {new.mean():.3f}; best-known / bound "
            f"{(best / old).mean():.3f} -> {(best / new).mean():.3f}"
        )
    print(f"{time.perf_counter() - began:.0f} s")


if __name__ == "__main__":
    main()
