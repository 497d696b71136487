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


def seed_band(folders: list[Path], key: str = "ep_return", step: float = 50_000.0,
              csv_name: str = "curves.csv") -> dict[str, list[float]]:
    """Mean and min-max band over seeds of a run column, on a common step grid.

    Each seed's column is averaged into windows ``(k step, (k + 1) step]`` of env steps
    (episode-weighted where the file has an ``episodes`` column); the grid covers the windows
    every seed reached.

    Returns:
        ``{"steps": window ends, "mean": ..., "lo": ..., "hi": ..., "n_seeds": [n]}``; empty
        lists when no seed has the column.
    """
    per_seed = []
    for folder in folders:
        rows = _rows(Path(folder) / csv_name)
        sums: dict[int, list[float]] = {}
        for r in rows:
            if r.get(key) in (None, ""):
                continue
            w = float(r["episodes"]) if r.get("episodes") not in (None, "") else 1.0
            if w <= 0:
                continue
            b = int((float(r["steps"]) - 1.0) // step)  # window (b step, (b + 1) step]
            acc = sums.setdefault(b, [0.0, 0.0])
            acc[0] += w * float(r[key])
            acc[1] += w
        if sums:
            per_seed.append({b: s / n for b, (s, n) in sums.items() if n > 0})
    xs, mean, lo, hi = _band(per_seed)
    return {"steps": [(b + 1) * step for b in xs], "mean": mean, "lo": lo, "hi": hi,
            "n_seeds": [len(per_seed)]}


def _band(per_seed: list[dict]) -> tuple[list, list[float], list[float], list[float]]:
    """The keys every seed's ``{x: value}`` has, in order, and the mean, lowest and highest
    value over the seeds at each (empty lists without seeds)."""
    if not per_seed:
        return [], [], [], []
    xs = sorted(set.intersection(*(set(d) for d in per_seed)))
    vals = [[d[x] for d in per_seed] for x in xs]
    return xs, [sum(v) / len(v) for v in vals], [min(v) for v in vals], [max(v) for v in vals]


def plot_seed_bands(groups: dict[str, list[Path]], out_png: Path, key: str = "ep_return",
                    label: str = "training reward per episode", marks: dict[str, float] | None = None,
                    step: float = 50_000.0) -> Path:
    """The paper's Fig. 3a with seeds: per group (a method), the mean of ``key`` over its seeds'
    runs and the band between the lowest and the highest seed; ``marks`` draws vertical lines
    (e.g. ``{"t_start": 5e5, "t_end": 1.5e6}``)."""
    fig, axes = _subplots(1, 1, figsize=(8, 4.5))
    ax = axes
    for name, folders in groups.items():
        band = seed_band(folders, key, step)
        if not band["steps"]:
            continue
        line = ax.plot(band["steps"], band["mean"], label=f"{name} ({band['n_seeds'][0]} seeds)")[0]
        ax.fill_between(band["steps"], band["lo"], band["hi"], color=line.get_color(), alpha=0.2)
    for text, x in (marks or {}).items():
        ax.axvline(x, color="grey", ls="--", lw=1)
        ax.text(x, 1.0, f" {text}", transform=ax.get_xaxis_transform(), va="top", fontsize=9, color="grey")
    ax.set_title(label)
    return _finish(fig, [ax], out_png)


def plot_seed_wins(groups: dict[str, list[Path]], out_png: Path) -> Path:
    """The paper's Fig. 3b with seeds: win rate against the in-training evaluation opponent at
    each evaluation, mean over a group's seeds and the band between the lowest and highest."""
    fig, axes = _subplots(1, 1, figsize=(8, 4.5))
    ax = axes
    for name, folders in groups.items():
        per_seed = []
        for folder in folders:
            by: dict[float, list[int]] = {}
            for r in _rows(Path(folder) / "evaluation.csv"):
                by.setdefault(float(r["steps"]), []).append(int(r["win"]))
            if by:
                per_seed.append({x: sum(v) / len(v) for x, v in by.items()})
        xs, mean, lo, hi = _band(per_seed)
        if not xs:
            continue
        line = ax.plot(xs, mean, "o-", label=f"{name} ({len(per_seed)} seeds)")[0]
        ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
    ax.set_title("win rate against the evaluation opponent across training")
    ax.set_ylim(-0.05, 1.05)
    return _finish(fig, [ax], out_png)
