#!/usr/bin/env python
"""Print docs/study.md's tables from the folders `pincal study` wrote.

    pincal study -o GRID                      # the default grid (every evaluation per row)
    pincal study --explain -o EXPLAIN         # the win-rate experiment
    pincal study --poses paper -o PAPERGRID   # optional: the paper's pose sets
    python tools/study_tables.py GRID EXPLAIN [PAPERGRID]

Everything printed is computed from those folders' CSV files (study.csv,
explanation.csv), with the same functions the notebook uses.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path


def read_rows(path: Path) -> list[dict]:
    def value(v: str):
        if v in ("True", "False"):
            return v == "True"
        try:
            return int(v)
        except ValueError:
            try:
                return float(v)
            except ValueError:
                return v

    with open(path, newline="") as f:
        lines = [line for line in f if not line.startswith("#")]
    rows = [{k: value(v) for k, v in r.items()} for r in csv.DictReader(lines)]
    for r in rows:  # identifiers stay strings
        for k in ("pose_set", "error_set", "model", "method", "evaluate"):
            if k in r:
                r[k] = str(r[k])
    return rows


def main(argv: list[str]) -> int:
    from pincal.study import (
        explanation_statements,
        markdown_identification_by_pose_set,
        markdown_reduction_vs_noise,
        markdown_win_rates,
        model_error_statements,
        win_rates,
    )

    if len(argv) < 2:
        print(__doc__)
        return 2
    grid = read_rows(Path(argv[0]) / "study.csv")
    for model in ("physical", "seed60"):
        print(f"\n### Figures 6-8 layout, {model}: parameter error reduction [%]\n")
        print(markdown_identification_by_pose_set(grid, model))
    for metric in ("pos", "rot"):
        for model in ("physical", "seed60"):
            print(f"\n### Figure {9 if metric == 'pos' else 10} layout, {model}, pose set 3: "
                  f"max {'position' if metric == 'pos' else 'orientation'} error reduction [%]\n")
            print(markdown_reduction_vs_noise(grid, model, metric))
    expl = read_rows(Path(argv[1]) / "explanation.csv")
    pos, rot = win_rates(expl), win_rates(expl, metric="rot")
    print("\n### Win rates, position\n")
    print(markdown_win_rates(pos))
    print("\n### Win rates, orientation\n")
    print(markdown_win_rates(rot))
    print()
    for s in explanation_statements(pos) + model_error_statements(expl):
        print(f"* {s}")
    if len(argv) > 2:
        paper = read_rows(Path(argv[2]) / "study.csv")
        for model in ("physical", "seed60"):
            print(f"\n### Paper pose sets, Figures 6-8 layout, {model}\n")
            print(markdown_identification_by_pose_set(paper, model))
        for model in ("physical", "seed60"):
            print(f"\n### Paper pose sets, Figure 9 layout, {model}\n")
            print(markdown_reduction_vs_noise(paper, model, "pos"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
