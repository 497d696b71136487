"""Training-curve figures from a run folder's ``curves.csv`` and ``evaluation.csv``."""

from __future__ import annotations

import csv
from pathlib import Path


def _rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def _series(rows: list[dict], key: str) -> tuple[list[float], list[float]]:
    xs, ys = [], []
    for r in rows:
        if r.get(key) not in (None, ""):
            xs.append(float(r["steps"]))
            ys.append(float(r[key]))
    return xs, ys


def _smooth(ys: list[float], k: int = 5) -> list[float]:
    out = []
    for i in range(len(ys)):
        w = ys[max(0, i - k + 1): i + 1]
        out.append(sum(w) / len(w))
    return out


def _subplots(nrows: int, ncols: int, figsize: tuple[float, float]):
    """A figure on the non-interactive backend (figures are written to files, never shown)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, figsize=figsize)


def _finish(fig, axes, out_png: Path, xlabel: str = "env steps") -> Path:
    """Label and grid every panel, put the legend (if any line has a label) in the first, write
    ``out_png`` and close the figure."""
    import matplotlib.pyplot as plt

    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    if axes[0].get_legend_handles_labels()[0]:  # e.g. no run had evaluation races: no legend
        axes[0].legend()
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return out_png


def plot_runs(runs: dict[str, Path], out_png: Path, title: str = "training curves") -> Path:
    """One figure: episode return, laps per episode, progress, t_s and CBF interference per method."""
    panels = [("ep_return", "episode return"), ("progress_m", "progress per episode (m)"),
              ("laps", "laps per episode"), ("t_s", "curriculum t_s"),
              ("interference", "CBF interference |u - u_ref|"), ("fps", "steps/s (this run)")]
    fig, axes = _subplots(2, 3, figsize=(14, 7))
    for ax, (key, label) in zip(axes.flat, panels):
        for name, folder in runs.items():
            xs, ys = _series(_rows(Path(folder) / "curves.csv"), key)
            if xs:
                ax.plot(xs, _smooth(ys) if key not in ("t_s",) else ys, label=name)
        ax.set_title(label)
    fig.suptitle(title)
    return _finish(fig, list(axes.flat), out_png)


def plot_wins(runs: dict[str, Path], out_png: Path) -> Path:
    """Win rate and laps completed against the evaluation opponent across training."""
    fig, axes = _subplots(1, 2, figsize=(10, 4))
    for name, folder in runs.items():
        rows = _rows(Path(folder) / "evaluation.csv")
        by: dict[float, list[dict]] = {}
        for r in rows:
            by.setdefault(float(r["steps"]), []).append(r)
        xs = sorted(by)
        if not xs:
            continue
        axes[0].plot(xs, [sum(int(r["win"]) for r in by[x]) / len(by[x]) for x in xs], "o-", label=name)
        axes[1].plot(xs, [sum(int(r["ego_laps"]) for r in by[x]) / len(by[x]) for x in xs], "o-", label=name)
    axes[0].set_title("win rate vs evaluation opponent")
    axes[1].set_title("laps completed per race")
    return _finish(fig, axes, out_png)


def plot_selection(runs: dict[str, Path], out_png: Path) -> Path:
    """Wins and laps of each run's candidates on the validation races (``RUN/selection/``), the
    chosen one circled: how a run's policy changes late in training, on tracks it never saw."""
    import json

    fig, axes = _subplots(1, 2, figsize=(10, 4))
    for name, folder in runs.items():
        p = Path(folder) / "selection" / "summary.json"
        if not p.exists():
            continue
        s = json.loads(p.read_text())
        xs = [c["steps"] for c in s["candidates"]]
        line = axes[0].plot(xs, [c["win_rate"] for c in s["candidates"]], "o-", label=name)[0]
        axes[1].plot(xs, [c["mean_laps"] for c in s["candidates"]], "o-", color=line.get_color())
        b = s["best"]
        axes[0].plot([b["steps"]], [b["win_rate"]], "o", ms=14, mfc="none", color=line.get_color())
        axes[1].plot([b["steps"]], [b["mean_laps"]], "o", ms=14, mfc="none", color=line.get_color())
    axes[0].set_title("validation win rate vs opponent (circled: chosen)")
    axes[1].set_title("validation laps per race")
    return _finish(fig, axes, out_png, "env steps of the candidate")
