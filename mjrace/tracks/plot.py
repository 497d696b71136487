"""Top-down plots of a track (matplotlib, Agg backend: works without a display)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mjrace.tracks.track import Track  # noqa: E402


@dataclass(frozen=True)
class PlotStyle:
    """Colours and sizes of :func:`plot_track`.

    Attributes:
        boundary_color: colour of the left/right boundaries.
        centerline_color: colour of the dashed centerline.
        road_color: fill colour of the road.
        start_color: colour of the start/finish line.
        arrow_color: colour of the driving-direction arrow.
        raceline_color: colour of an optional racing line.
        arrow_length_frac: arrow length as a fraction of the track's bounding-box size.
        sample_step_m: spacing of the plotted samples (coarsened for long tracks).
        figsize: figure size in inches when a new figure is made.
        dpi: resolution of saved PNGs.
    """

    boundary_color: str = "black"
    centerline_color: str = "0.5"
    road_color: str = "0.85"
    start_color: str = "red"
    arrow_color: str = "tab:blue"
    raceline_color: str = "tab:orange"
    arrow_length_frac: float = 0.08
    sample_step_m: float = 0.5
    figsize: tuple[float, float] = (7.0, 6.0)
    dpi: int = 120


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def plot_track(track: Track, ax=None, raceline: np.ndarray | None = None, style: PlotStyle | None = None):
    """Draw ``track`` (road, boundaries, centerline, start line, direction arrow) on ``ax``.

    Args:
        track: the track.
        ax: a matplotlib Axes (a new figure is made when ``None``).
        raceline: optional ``(M, 2)`` racing line to overlay.
        style: colours and sizes.

    Returns:
        the Axes.
    """
    st = style or PlotStyle()
    if ax is None:
        _, ax = plt.subplots(figsize=st.figsize)
    step = max(st.sample_step_m, track.length / 5000)
    left, right = track.boundaries(step)
    c = track.xy(track.sample(step))
    # Road = outer boundary polygon filled, inner one cleared again.
    outer, inner = sorted((left, right), key=lambda b: -abs(_area(b)))
    ax.fill(outer[:, 0], outer[:, 1], color=st.road_color, zorder=0)
    ax.fill(inner[:, 0], inner[:, 1], color="white", zorder=0)
    for b in (left, right):
        bb = np.vstack([b, b[:1]])
        ax.plot(bb[:, 0], bb[:, 1], color=st.boundary_color, lw=1.2)
    cc = np.vstack([c, c[:1]])
    ax.plot(cc[:, 0], cc[:, 1], "--", color=st.centerline_color, lw=0.8)
    p0 = track.xy(0.0)
    n0 = track.normal(0.0)
    a = p0 + track.width_left(0.0) * n0
    b = p0 - track.width_right(0.0) * n0
    ax.plot([a[0], b[0]], [a[1], b[1]], color=st.start_color, lw=3, label="start/finish")
    span = float(np.max(np.ptp(np.vstack([left, right]), axis=0)))
    t0 = track.tangent(0.0) * st.arrow_length_frac * span
    ax.annotate("", xy=p0 + t0, xytext=p0,
                arrowprops={"arrowstyle": "-|>", "color": st.arrow_color, "lw": 2})
    if raceline is not None:
        r = np.asarray(raceline)
        rr = np.vstack([r, r[:1]])
        ax.plot(rr[:, 0], rr[:, 1], color=st.raceline_color, lw=1.2, label="racing line")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{track.name}: {track.length:.0f} m, {track.direction}, "
                 f"R_min {track.min_radius():.1f} m")
    return ax


def save_track_png(track: Track, path: str | Path, raceline: np.ndarray | None = None,
                   style: PlotStyle | None = None) -> Path:
    """Plot ``track`` and save it as a PNG; returns the path."""
    st = style or PlotStyle()
    fig, ax = plt.subplots(figsize=st.figsize)
    plot_track(track, ax=ax, raceline=raceline, style=st)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=st.dpi, bbox_inches="tight")
    plt.close(fig)
    return path
