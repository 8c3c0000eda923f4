"""Write the shipped reference table (evaluation/data/best_known.json.gz) from a best-known store.

    combrl solve --task all --optimise --budget 100000 --store results/references/best_known.sqlite
    python benchmarks/ship_references.py --store results/references/best_known.sqlite

Every map of the three tasks' evaluation sets must have a score whose episode re-plays to it.
"""

import argparse
from pathlib import Path

from combrl.evaluation import BestKnownStore
from combrl.evaluation.references import REFERENCES_FILE, write_references


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default="results/best_known.sqlite")
    parser.add_argument("--out", type=Path, default=REFERENCES_FILE)
    args = parser.parse_args()
    with BestKnownStore(args.store, create=False) as store:
        print(write_references(store, args.out))


if __name__ == "__main__":
    main()
