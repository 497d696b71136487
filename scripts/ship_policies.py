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
METHODS = ("ours", "ours-no-cbf", "thakkar", "e2e", "ours-no-curriculum")


def reward_after_t_end(runs_root: Path, method: str = "ours", baseline: str = "ours-no-curriculum") -> dict:
    """Mean episode return of ``method`` and ``baseline`` over the rollouts after the method's
    t_end (the paper's "training rewards" comparison, same step range for both)."""
    import csv
    import json

    from mjrace.train.config import load_method_config

    run = runs_root / method
    cfg = load_method_config(run / "config.yaml")
    total = json.loads((run / "run.json").read_text())["total_steps"]
    t_end = cfg.curriculum.t_end_frac * total
    out = {"t_end": t_end, "total_steps": total}
    for name in (method, baseline):
        rows = list(csv.DictReader(open(runs_root / name / "curves.csv")))
        vals = [float(r["ep_return"]) for r in rows if r["ep_return"] and float(r["steps"]) > t_end]
        laps = [float(r["laps"]) for r in rows if r["laps"] and float(r["steps"]) > t_end]
        out[name] = {"mean_ep_return": sum(vals) / max(1, len(vals)), "mean_laps": sum(laps) / max(1, len(laps)),
                     "rollouts": len(vals)}
    return out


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
    if "ours" in runs and "ours-no-curriculum" in runs:
        import json

        cmp = reward_after_t_end(runs_root)
        (ROOT / "docs" / "training_rewards.json").write_text(json.dumps(cmp, indent=2) + "\n")
        print(json.dumps(cmp, indent=2))


if __name__ == "__main__":
    main()
