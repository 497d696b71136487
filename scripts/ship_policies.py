"""Copy trained policies into mjrace/assets/policies/ and draw the training curves into docs/.

    python scripts/ship_policies.py [RUN_ROOT] [--suffix SUFFIX] [--ship-suffix S] [--methods ours,...]
                                    [--pick final|val-best]

For each method with RUN_ROOT/<method><SUFFIX>/policy.zip: mjrace/assets/policies/<method><SUFFIX>.zip
(actor weights and normalisation statistics, no optimiser), and beside it .curves.csv and
.evaluation.csv (the run's curves and evaluation races). ``--pick val-best`` ships the run's
``policy_val_best.zip`` instead (the candidate ``mjrace select-checkpoint`` chose on the validation
tracks), its selection table as .selection.json, and the figure docs/training_selection<SUFFIX>.png. Figures:
docs/training_curves<SUFFIX>.png and docs/training_wins<SUFFIX>.png (``-`` written ``_``);
with both ``ours`` and ``ours-no-curriculum``, docs/training_rewards<SUFFIX>.json (mean return
after t_end). The suffix names a budget, e.g. ``--suffix=-2m`` (with ``=``: the value starts
with a dash) for the runs in RUN_ROOT/ours-2m, ... ``--ship-suffix`` names the shipped files and
figures instead (default: the same suffix; ``--ship-suffix ""`` ships the runs in
RUN_ROOT/<method>-2m as the plain agent names ``ours``, ...).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from mjrace.train.plots import plot_runs, plot_selection, plot_wins

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("ours", "ours-no-cbf", "thakkar", "e2e", "ours-no-curriculum")


def reward_after_t_end(runs_root: Path, method: str = "ours", baseline: str = "ours-no-curriculum",
                       suffix: str = "") -> dict:
    """Mean episode return of ``method`` and ``baseline`` over the rollouts after the method's
    t_end (the paper's "training rewards" comparison, same step range for both)."""
    import csv

    from mjrace.train.config import load_method_config

    run = runs_root / f"{method}{suffix}"
    cfg = load_method_config(run / "config.yaml")
    total = json.loads((run / "run.json").read_text())["total_steps"]
    t_end = cfg.curriculum.t_end_frac * total
    out = {"t_end": t_end, "total_steps": total}
    for name in (method, baseline):
        rows = list(csv.DictReader(open(runs_root / f"{name}{suffix}" / "curves.csv")))
        vals = [float(r["ep_return"]) for r in rows if r["ep_return"] and float(r["steps"]) > t_end]
        laps = [float(r["laps"]) for r in rows if r["laps"] and float(r["steps"]) > t_end]
        out[name] = {"mean_ep_return": sum(vals) / max(1, len(vals)), "mean_laps": sum(laps) / max(1, len(laps)),
                     "rollouts": len(vals)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs_root", nargs="?", default=str(ROOT / "runs"))
    ap.add_argument("--suffix", default="", help="run folder and shipped name suffix, e.g. -2m")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--ship-suffix", default=None, help="suffix of the shipped names (default: --suffix)")
    ap.add_argument("--pick", choices=("final", "val-best"), default="final",
                    help="the run's last policy, or the one chosen on validation races")
    a = ap.parse_args()
    runs_root, sfx = Path(a.runs_root), a.suffix
    ship = sfx if a.ship_suffix is None else a.ship_suffix
    fig = ship.replace("-", "_")  # docs/training_curves_2m.png for --suffix -2m
    dest = ROOT / "mjrace" / "assets" / "policies"
    dest.mkdir(parents=True, exist_ok=True)
    runs = {}
    for m in a.methods.split(","):
        run = runs_root / f"{m}{sfx}"
        if not (run / "policy.zip").exists():
            print(f"{m}{sfx}: no policy yet")
            continue
        src = run / ("policy.zip" if a.pick == "final" else "policy_val_best.zip")
        if not src.exists():
            raise SystemExit(f"{src}: missing; run `mjrace select-checkpoint {run}` first")
        runs[m] = run
        shutil.copyfile(src, dest / f"{m}{ship}.zip")
        if a.pick == "val-best":
            shutil.copyfile(run / "selection" / "summary.json", dest / f"{m}{ship}.selection.json")
        for name in ("curves.csv", "evaluation.csv"):
            if (run / name).exists():
                shutil.copyfile(run / name, dest / f"{m}{ship}.{name}")
        print(f"{m}{sfx}: shipped {dest / (m + ship + '.zip')}")
    title = f"PPO training on paper16 (16 envs){' ' + sfx.lstrip('-') if sfx else ''}"
    plot_runs(runs, ROOT / "docs" / f"training_curves{fig}.png", title)
    plot_wins(runs, ROOT / "docs" / f"training_wins{fig}.png")
    if a.pick == "val-best":
        plot_selection(runs, ROOT / "docs" / f"training_selection{fig}.png")
    if "ours" in runs and "ours-no-curriculum" in runs:
        cmp = reward_after_t_end(runs_root, suffix=sfx)
        (ROOT / "docs" / f"training_rewards{fig}.json").write_text(json.dumps(cmp, indent=2) + "\n")
        print(json.dumps(cmp, indent=2))


if __name__ == "__main__":
    main()
