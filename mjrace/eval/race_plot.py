"""Pictures of races and tournaments (matplotlib, Agg backend: no display needed).

* :func:`plot_race` (``mjrace race --plot race.png``): one top-down map per car with the road,
  the walls, the racing line and the start/finish line, the car's path coloured by its speed
  (one colour scale for every car), and its wall hits, car contacts and overtakes marked; below,
  every car's speed over race time with the same events, and a lap-time panel.
* :func:`plot_win_matrix` (``mjrace tournament``, ``win_matrix.png``): the win matrix as a heat
  map, each cell coloured by the row agent's share of the decided races against the column
  agent and labelled with the wins and losses.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

from mjrace.errors import MjraceError  # noqa: E402
from mjrace.eval.race_runner import check_output_path  # noqa: E402
from mjrace.eval.trace import RaceTrace  # noqa: E402
from mjrace.vehicle.car_mjcf import CarLook  # noqa: E402

RGBA = tuple[float, float, float, float]


@dataclass(frozen=True)
class RacePlotStyle:
    """Sizes and colours of :func:`plot_race`.

    Attributes:
        map_width_in: width of one car's map panel, inches.
        map_height_in: height of the map row, inches.
        lower_height_in: height of the speed and lap-time row, inches.
        dpi: resolution of the PNG.
        speed_cmap: colour map of the path speed (shared by every car).
        path_width: line width of a car's own path.
        other_path_width: line width of the other cars' paths (grey, under the own path).
        other_path_color: colour of the other cars' paths.
        after_color: colour of a car's (dotted) path after its race ended (a finished car
            coasts on; its wall hits then still count in the results).
        road_color: fill colour of the road.
        ground_color: colour around the road.
        wall_color: colour of the walls (drawn on the track boundaries).
        wall_width: line width of the walls.
        raceline_color: colour of the dashed racing line.
        start_colors: the two colours of the chequered start/finish line.
        marker_size: size of the event markers.
        sample_step_m: spacing of the boundary samples (coarsened for long tracks).
        car_colors: colour of each car in the speed and lap-time panels, cycled (the video's
            car colours, :class:`~mjrace.vehicle.car_mjcf.CarLook`).
    """

    map_width_in: float = 6.5
    map_height_in: float = 5.6
    lower_height_in: float = 3.6
    dpi: int = 110
    speed_cmap: str = "viridis"
    path_width: float = 2.2
    other_path_width: float = 1.0
    other_path_color: str = "0.55"
    after_color: str = "0.2"
    road_color: str = "0.84"
    ground_color: str = "#e9efe4"
    wall_color: str = "0.15"
    wall_width: float = 1.6
    raceline_color: str = "black"
    start_colors: tuple[str, str] = ("black", "white")
    marker_size: float = 70.0
    sample_step_m: float = 0.5
    car_colors: tuple[RGBA, ...] = CarLook().colors


#: How each event kind is drawn: (marker, face colour, legend label).
EVENT_STYLE: dict[str, tuple[str, str, str]] = {
    "wall": ("X", "#e8431f", "wall hit"),
    "contact": ("o", "#ff9f1c", "car contact"),
    "rear_end": ("D", "#c2187a", "hit a car from behind"),
    "overtake": ("^", "#2fbf40", "overtook"),
    "overtaken": ("v", "#7a3db8", "was overtaken"),
}


def check_png_path(path: str | os.PathLike) -> Path:
    """Fail before the race if a PNG cannot be written at ``path``."""
    return check_output_path(path, ".png", "plot")


def _segments(segs: np.ndarray) -> Sequence[ArrayLike]:
    # An (N, 2, 2) array is a valid segment list; the matplotlib stub only names sequences.
    return cast(Sequence[ArrayLike], segs)


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _draw_track(ax, trace: RaceTrace, st: RacePlotStyle) -> None:
    """Road, walls, racing line and a chequered start/finish line."""
    track = trace.track
    step = max(st.sample_step_m, track.length / 5000)
    left, right = track.boundaries(step)
    outer, inner = sorted((left, right), key=lambda b: -abs(_area(b)))
    ax.set_facecolor(st.ground_color)
    ax.fill(outer[:, 0], outer[:, 1], color=st.road_color, zorder=0)
    ax.fill(inner[:, 0], inner[:, 1], color=st.ground_color, zorder=0)
    for b in (left, right):
        bb = np.vstack([b, b[:1]])
        ax.plot(bb[:, 0], bb[:, 1], color=st.wall_color, lw=st.wall_width, zorder=1)
    if trace.raceline_xy is not None:
        r = np.vstack([trace.raceline_xy, trace.raceline_xy[:1]])
        ax.plot(r[:, 0], r[:, 1], "--", color=st.raceline_color, lw=0.8, alpha=0.7, zorder=2)
    # Start/finish: a line across the road split into alternating squares.
    p0, n0 = track.xy(0.0), track.normal(0.0)
    wl, wr = float(track.width_left(0.0)), float(track.width_right(0.0))
    edges = np.linspace(wl, -wr, 9)
    for k in range(len(edges) - 1):
        a, b = p0 + edges[k] * n0, p0 + edges[k + 1] * n0
        ax.plot([a[0], b[0]], [a[1], b[1]], color=st.start_colors[k % 2], lw=4.0,
                solid_capstyle="butt", zorder=3)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _event_points(trace: RaceTrace, car: int) -> dict[str, list[tuple[float, float, float]]]:
    """Per drawn kind, ``(time, x, y)`` of car ``car``'s events (overtakes both ways)."""
    out: dict[str, list[tuple[float, float, float]]] = {k: [] for k in EVENT_STYLE}
    for e in trace.events:
        if e.car == car:
            out[e.kind].append((e.time, e.x, e.y))
        elif e.kind == "overtake" and e.other == car:
            k = _index_at(trace, e.time)
            x, y = (float(v) for v in trace.xy[k, car])
            out["overtaken"].append((e.time, x, y))
    return out


def _index_at(trace: RaceTrace, t: float) -> int:
    return int(np.clip(np.searchsorted(trace.time, t - 1e-9), 0, len(trace.time) - 1))


def _car_title(trace: RaceTrace, i: int) -> str:
    res = trace.result or {}
    cars = res.get("cars") or []
    name = trace.agents[i]
    if i >= len(cars):
        return f"car {i}: {name}"
    c = cars[i]
    pos = c.get("position")
    total = c.get("total_time_s")
    end = "" if c.get("end_reason") in (None, "race_finished") else f", {c['end_reason']}"
    time = f"{total:.2f} s" if total is not None else f"{c.get('laps_completed', 0)} laps"
    return (f"car {i}: {name}  P{pos if pos is not None else '-'}, {time}{end}\n"
            f"walls {c.get('wall_collisions', 0)}, car contacts {c.get('opponent_collisions', 0)}, "
            f"max {float(np.max(trace.speed[:, i])):.1f} m/s")


def _lap_panel(ax, trace: RaceTrace, st: RacePlotStyle) -> None:
    res = trace.result or {}
    cars = res.get("cars") or []
    n = trace.n_cars
    laps = [list(c.get("lap_times_s") or []) for c in cars] or [[] for _ in range(n)]
    n_laps = max((len(v) for v in laps), default=0)
    ref = res.get("raceline_lap_time_s")
    if n_laps == 0:
        ax.text(0.5, 0.5, "no lap completed", ha="center", va="center", transform=ax.transAxes)
    width = 0.8 / max(n, 1)
    top = 0.0
    for i, times in enumerate(laps):
        x = np.arange(1, len(times) + 1) + (i - 0.5 * (n - 1)) * width
        color = st.car_colors[i % len(st.car_colors)]
        bars = ax.bar(x, times, width=0.92 * width, color=color, label=f"car {i}: {trace.agents[i]}")
        ax.bar_label(bars, fmt="%.2f", fontsize=7, padding=1)
        top = max([top, *times])
    if ref:
        ax.axhline(ref, color="black", ls="--", lw=1.0, label=f"racing line {ref:.2f} s")
        top = max(top, ref)
    ax.set_xticks(np.arange(1, n_laps + 1))
    ax.set_xlim(0.4, max(n_laps, 1) + 0.6)
    ax.set_ylim(0, 1.3 * top if top > 0 else 1.0)
    ax.set_xlabel("lap")
    ax.set_ylabel("lap time (s)")
    ax.set_title("lap times")
    ax.legend(fontsize=7, loc="upper left", ncol=n + 1)
    ax.grid(axis="y", alpha=0.3)


def _speed_panel(ax, trace: RaceTrace, st: RacePlotStyle) -> None:
    res = trace.result or {}
    cars = res.get("cars") or []
    for i in range(trace.n_cars):
        color = st.car_colors[i % len(st.car_colors)]
        on = trace.racing[:, i]
        ax.plot(trace.time, np.where(on, trace.speed[:, i], np.nan), color=color, lw=1.2,
                label=f"car {i}: {trace.agents[i]}")
        if not on.all():
            k = max(int(np.argmin(on)) - 1, 0)  # join the faint part to the end of the race
            ax.plot(trace.time[k:], trace.speed[k:, i], color=color, lw=0.8, alpha=0.35)
        laps = cars[i].get("lap_times_s") if i < len(cars) else None
        for t_lap in np.cumsum(laps or []):
            ax.axvline(float(t_lap), color=color, ls=":", lw=1.0)
        for kind, pts in _event_points(trace, i).items():
            if not pts:
                continue
            marker, face, _ = EVENT_STYLE[kind]
            t = np.array([p[0] for p in pts])
            v = trace.speed[[_index_at(trace, tt) for tt in t], i]
            ax.scatter(t, v, marker=marker, s=0.6 * st.marker_size, c=face, edgecolors="black",
                       linewidths=0.6, zorder=4)
    ax.set_xlabel("race time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_title("speed (dotted: lap completed; faint: after the car's race ended)")
    ax.set_xlim(0.0, float(trace.time[-1]) if len(trace.time) else 1.0)
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")


def figure_size(n_cars: int, style: RacePlotStyle | None = None) -> tuple[float, float]:
    """Size (inches) of :func:`plot_race`'s figure for ``n_cars`` cars; the PNG is this times
    ``style.dpi`` pixels."""
    st = style or RacePlotStyle()
    return (max(n_cars, 2) * st.map_width_in, st.map_height_in + st.lower_height_in)


def plot_race(trace: RaceTrace, path: str | os.PathLike, style: RacePlotStyle | None = None) -> Path:
    """Write the race figure of a filled ``trace`` to the PNG ``path``; returns the path."""
    st = style or RacePlotStyle()
    fig = race_figure(trace, st)
    out = Path(path)
    fig.savefig(out, dpi=st.dpi, format="png")
    plt.close(fig)
    return out


def race_figure(trace: RaceTrace, style: RacePlotStyle | None = None):
    """The race figure of a filled ``trace`` (a matplotlib Figure; :func:`plot_race` saves it).

    Its first ``n_cars`` axes are the car maps, then the speed and the lap-time panels."""
    st = style or RacePlotStyle()
    if trace.track is None or trace.result is None or len(trace.time) == 0:
        raise MjraceError("the race trace is empty: pass it to run_race(..., trace=...) first")
    n = trace.n_cars
    fig = plt.figure(figsize=figure_size(n, st), layout="constrained")
    gs = fig.add_gridspec(2, 2 * n, height_ratios=[st.map_height_in, st.lower_height_in])
    maps = [fig.add_subplot(gs[0, 2 * i:2 * i + 2]) for i in range(n)]
    vmax = float(np.max(trace.speed)) if trace.speed.size else 1.0
    norm = Normalize(vmin=0.0, vmax=max(vmax, 1e-3))
    lc = None
    counts = {k: 0 for k in EVENT_STYLE}
    for i, ax in enumerate(maps):
        _draw_track(ax, trace, st)
        for j in range(n):
            if j != i:
                ax.plot(trace.xy[:, j, 0], trace.xy[:, j, 1], color=st.other_path_color,
                        lw=st.other_path_width, zorder=4)
        on = trace.racing[1:, i]  # segment k -> k+1 belongs to the step the car raced
        segs = np.stack([trace.xy[:-1, i], trace.xy[1:, i]], axis=1)
        lc = LineCollection(_segments(segs[on]), cmap=st.speed_cmap, norm=norm,
                            linewidths=st.path_width, zorder=5, capstyle="round")
        lc.set_array(0.5 * (trace.speed[:-1, i] + trace.speed[1:, i])[on])
        ax.add_collection(lc)
        if not on.all():
            ax.add_collection(LineCollection(_segments(segs[~on]), colors=st.after_color,
                                             linewidths=st.other_path_width, linestyles=":",
                                             zorder=5))
        for kind, pts in _event_points(trace, i).items():
            counts[kind] += len(pts)
            if pts:
                marker, face, _ = EVENT_STYLE[kind]
                ax.scatter([p[1] for p in pts], [p[2] for p in pts], marker=marker,
                           s=st.marker_size, c=face, edgecolors="black", linewidths=0.8, zorder=6)
        ax.set_title(_car_title(trace, i), fontsize=9,
                     color=st.car_colors[i % len(st.car_colors)][:3])
    assert lc is not None
    fig.colorbar(lc, ax=maps, label="speed (m/s)", shrink=0.85, pad=0.02)
    handles = [
        Line2D([], [], color=st.wall_color, lw=st.wall_width, label="walls"),
        Line2D([], [], color=st.raceline_color, ls="--", lw=0.8, label="racing line"),
        Line2D([], [], color="black", lw=4.0, ls=(0, (1, 1)), label="start/finish"),
        Line2D([], [], color=st.other_path_color, lw=st.other_path_width, label="other cars"),
        Line2D([], [], color=st.after_color, lw=st.other_path_width, ls=":",
               label="after its race ended"),
    ]
    for kind, (marker, face, label) in EVENT_STYLE.items():
        handles.append(Line2D([], [], ls="", marker=marker, markerfacecolor=face,
                              markeredgecolor="black", markersize=8, label=f"{label} ({counts[kind]})"))
    fig.legend(handles=handles, loc="outside lower center", ncol=(len(handles) + 1) // 2,
               fontsize=8, frameon=False)
    _speed_panel(fig.add_subplot(gs[1, :n] if n > 1 else gs[1, 0]), trace, st)
    _lap_panel(fig.add_subplot(gs[1, n:] if n > 1 else gs[1, 1]), trace, st)
    res = trace.result
    winner = res.get("winner") or "none"
    laps = res.get("laps")
    fig.suptitle(f"race on {res.get('track', trace.track.name)}: {laps} lap{'' if laps == 1 else 's'}, "
                 f"seed {res.get('seed')}, winner {winner}", fontsize=12)
    return fig


@dataclass(frozen=True)
class WinMatrixStyle:
    """Sizes and colours of :func:`plot_win_matrix`.

    Attributes:
        cell_in: size of one cell, inches.
        min_size_in: smallest figure side, inches.
        dpi: resolution of the PNG.
        cmap: colour map of the win share (0: row lost every decided race, 1: won every one).
        empty_color: colour of the diagonal and of pairs with no decided race.
    """

    cell_in: float = 1.3
    min_size_in: float = 4.5
    dpi: int = 120
    cmap: str = "RdBu"
    empty_color: str = "0.85"


def plot_win_matrix(summary: dict[str, Any], path: str | os.PathLike,
                    style: WinMatrixStyle | None = None) -> Path:
    """Write the tournament's win matrix (``summary["wins"]``: row beat column) as a heat map
    PNG at ``path``; returns the path."""
    st = style or WinMatrixStyle()
    fig = win_matrix_figure(summary, st)
    out = Path(path)
    fig.savefig(out, dpi=st.dpi, bbox_inches="tight", format="png")
    plt.close(fig)
    return out


def win_matrix_figure(summary: dict[str, Any], style: WinMatrixStyle | None = None):
    """The heat map of :func:`plot_win_matrix` as a matplotlib Figure; its image holds the row
    agent's share of the decided races against the column agent (masked: none decided)."""
    st = style or WinMatrixStyle()
    agents = list(summary["wins"])
    n = len(agents)
    wins = np.array([[summary["wins"][a][b] for b in agents] for a in agents], dtype=float)
    decided = wins + wins.T
    share = np.full((n, n), np.nan)
    np.divide(wins, decided, out=share, where=decided > 0)
    np.fill_diagonal(share, np.nan)
    side = max(st.min_size_in, st.cell_in * n + 2.5)
    fig, ax = plt.subplots(figsize=(side + 1.0, side))
    cmap = matplotlib.colormaps[st.cmap].with_extremes(bad=st.empty_color)
    im = ax.imshow(np.ma.masked_invalid(share), cmap=cmap, vmin=0.0, vmax=1.0)
    for r in range(n):
        for c in range(n):
            if r == c:
                continue
            text = f"{int(wins[r, c])}–{int(wins[c, r])}"
            v = share[r, c]
            dark = np.isfinite(v) and abs(v - 0.5) > 0.3
            ax.text(c, r, text, ha="center", va="center", fontsize=11,
                    color="white" if dark else "black")
    rates = summary.get("agents", {})

    def label(a: str) -> str:
        rate = rates.get(a, {}).get("win_rate")
        return a if rate is None else f"{a}\n({100 * rate:.0f} % of races)"

    ax.set_xticks(range(n), agents, rotation=30, ha="right")
    ax.set_yticks(range(n), [label(a) for a in agents])
    ax.set_xlabel("opponent (column)")
    ax.set_ylabel("agent (row)")
    ax.set_title(f"wins of row against column, {summary.get('n_races', 0)} races\n"
                 "cell: wins–losses (races nobody won left out); colour: row's share")
    fig.colorbar(im, ax=ax, label="row's share of wins", shrink=0.8)
    return fig
