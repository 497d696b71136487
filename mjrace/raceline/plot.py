"""Figure of a racing line: track, centerline, line coloured by speed, curvature profile."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from mjrace.tracks.track import Track


def plot_raceline(track: Track, line, path: str | Path, dpi: int = 120) -> Path:
    """Save a PNG: the track map with the line coloured by speed (left) and ``kappa(s)`` (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 5.5), gridspec_kw={"width_ratios": [1.3, 1]})
    step = max(track.length / 4000.0, 0.05)
    left, right = track.boundaries(step)
    for b in (left, right):
        bb = np.vstack([b, b[:1]])
        ax0.plot(bb[:, 0], bb[:, 1], color="0.25", lw=0.8)
    c = track.xy(track.sample(step))
    c = np.vstack([c, c[:1]])
    ax0.plot(c[:, 0], c[:, 1], "--", color="0.6", lw=0.6, label="centerline")
    pts = np.vstack([line.xy, line.xy[:1]])
    segs = np.stack([pts[:-1], pts[1:]], axis=1)
    # An (N, 2, 2) array is a valid segment list; the matplotlib stub only names sequences.
    lc = LineCollection(cast(Sequence[ArrayLike], segs), cmap="viridis", linewidths=1.8)
    lc.set_array(line.vx)
    ax0.add_collection(lc)
    fig.colorbar(lc, ax=ax0, label="speed (m/s)", shrink=0.8)
    ax0.set_aspect("equal")
    ax0.set_title(f"{track.name}: racing line, lap {line.lap_time:.2f} s")
    ax0.legend(loc="best", fontsize=8)
    ax1.plot(track.sample(step), track.curvature(track.sample(step)), color="0.6", lw=0.7,
             label="centerline")
    ax1.plot(line.s, line.kappa, color="C1", lw=1.0, label="racing line (own s)")
    ax1.set_xlabel("s (m)")
    ax1.set_ylabel("curvature (1/m)")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
