"""Copy trained policies into assets/policies/ and draw the training curves into docs/.

    python scripts/ship_policies.py [RUN_ROOT]

For each method with RUN_ROOT/<method>/policy.zip: assets/policies/<method>.zip (actor weights
and normalisation statistics, no optimiser), assets/policies/<method>.curves.csv and
.evaluation.csv (the run's curves and evaluation races). Figures: docs/training_curves.png and
docs/training_wins.png.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from mjrace.train.plots import plot_runs, plot_wins

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("ours", "ours-no-cbf", "thakkar", "e2e")


def main() -> None:
    runs_root = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "runs"
    dest = ROOT / "assets" / "policies"
    dest.mkdir(parents=True, exist_ok=True)
    runs = {}
    for m in METHODS:
        run = runs_root / m
        if not (run / "policy.zip").exists():
            print(f"{m}: no policy yet")
            continue
        runs[m] = run
        shutil.copyfile(run / "policy.zip", dest / f"{m}.zip")
        for name in ("curves.csv", "evaluation.csv"):
            if (run / name).exists():
                shutil.copyfile(run / name, dest / f"{m}.{name}")
        print(f"{m}: shipped {dest / (m + '.zip')}")
    plot_runs(runs, ROOT / "docs" / "training_curves.png", "PPO training on paper16 (16 envs)")
    plot_wins(runs, ROOT / "docs" / "training_wins.png")


if __name__ == "__main__":
    main()
