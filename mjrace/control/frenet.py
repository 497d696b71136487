"""Fast Frenet projection onto a path: a dense lookup table, and the angle wrap everyone uses.

:class:`FrenetTable` samples a path densely and projects a point with a windowed chord search
around the previous answer, which is what the CBF shield and the trackers call every control
step (the Track's own projection is exact but slower).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap_angle(a: float) -> float:
    """Angle wrapped into ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def fresh_hint(hint: tuple[float, int] | None, step: int) -> float | None:
    """The arc length of a projection hint ``(s, step it was found at)`` when it is from control
    step ``step`` or the one before, else ``None`` (older hints are stale: a global search)."""
    return hint[0] if hint is not None and hint[1] >= step - 1 else None


def project_hinted(curve, x: float, y: float, yaw: float | None, hint_s: float | None) -> tuple[float, float]:
    """``(s, e)`` of ``(x, y)`` on ``curve`` (a :class:`~mjrace.tracks.Track` or a path with its
    ``to_frenet`` and ``project_near``): without a hint a global search (on the branch running
    along ``yaw`` where the curve crosses or nears itself), else scalar Newton steps from the
    hint's arc length, which fall back to the search when they fail."""
    if hint_s is None:
        s, e = curve.to_frenet(np.array([x, y]), yaw=None if yaw is None else np.array(yaw))
        return float(s), float(e)
    return curve.project_near(x, y, hint_s)



@dataclass(frozen=True)
class FrenetTableConfig:
    """Resolution of the dense lookup table used for fast per-step Frenet projection.

    Attributes:
        step_m: spacing of the table samples along the path, metres (the chord error of a
            segment is ``step^2 / (8 R)``: 0.1 mm at 0.1 m on a 10 m radius).
        window_m: half-length of the search window around the previous arc length, metres; a
            car moves far less than this in one control step.
    """

    step_m: float = 0.1
    window_m: float = 4.0


@dataclass
class FrenetPoint:
    """A car's position in the Frenet frame of a path, with the path's local geometry.

    Attributes:
        s: arc length along the path, metres in ``[0, length)``.
        e: lateral offset, positive LEFT, metres.
        heading: path heading at ``s``, radians (unwrapped along the table).
        kappa: path curvature at ``s``, 1/m (positive in left turns).
        w_left: distance from the path to the left boundary at ``s``, metres.
        w_right: distance from the path to the right boundary at ``s``, metres.
    """

    s: float
    e: float
    heading: float
    kappa: float
    w_left: float
    w_right: float


class FrenetTable:
    """Fast scalar Frenet projection onto a :class:`~mjrace.tracks.Track` near a hint.

    :meth:`Track.to_frenet` is exact but costs ~250 us for one point (spline evaluations); a
    controller or the CBF needs it every step for one car whose arc length barely changes.
    This table samples the path densely once and projects onto the nearest chord inside a
    window around the hint (~10 us). Without a hint (first call, or when the car left the
    window) it falls back to the track's own projection.
    """

    def __init__(self, track, config: FrenetTableConfig | None = None):
        cfg = config or FrenetTableConfig()
        self.track = track
        self.config = cfg
        n = max(16, int(np.ceil(track.length / cfg.step_m)))
        s = np.linspace(0.0, track.length, n, endpoint=False)
        self.length = float(track.length)
        self.step = self.length / n
        self.n = n
        self.s = s
        self.xy = np.asarray(track.xy(s), dtype=float)
        self.heading = np.unwrap(np.asarray(track.heading(s), dtype=float))
        self.kappa = np.asarray(track.curvature(s), dtype=float)
        self.w_left = np.asarray(track.width_left(s), dtype=float)
        self.w_right = np.asarray(track.width_right(s), dtype=float)
        # Heading gain over one lap (2 pi for a simple loop) to wrap the unwrapped heading.
        self._turn = float(
            self.heading[-1]
            + wrap_angle(float(track.heading(0.0)) - self.heading[-1])
            - self.heading[0]
        )
        self._win = max(4, int(np.ceil(cfg.window_m / self.step)))
        self._offs = np.arange(-self._win, self._win + 1)
        # Python-float copies: scalar arithmetic on them is several times faster than on numpy
        # scalars, and the result feeds scalar controller code.
        self._xy_list = [(float(a), float(b)) for a, b in self.xy]
        self._x_list = self.xy[:, 0].tolist()
        self._y_list = self.xy[:, 1].tolist()
        self._heading_list = [float(v) for v in self.heading]
        self._kappa_list = [float(v) for v in self.kappa]
        self._wl_list = [float(v) for v in self.w_left]
        self._wr_list = [float(v) for v in self.w_right]

    def project(self, x: float, y: float, s_hint: float | None = None) -> FrenetPoint:
        """Frenet coordinates of ``(x, y)`` and the path geometry there."""
        x, y = float(x), float(y)
        if s_hint is None or not math.isfinite(s_hint):
            s0, _ = self.track.to_frenet(np.array([x, y]))
            s_hint = float(s0)
        n = self.n
        i0 = int(round((s_hint % self.length) / self.step)) % n
        win = self._win
        xs, ys = self._x_list, self._y_list
        for attempt in range(4):
            # Nearest sample in the window i0 - win .. i0 + win (cyclic): a plain loop over
            # Python floats, several times faster than numpy on 2 win + 1 = 81 points; the same
            # squared distances and the first minimum, as np.argmin would give.
            lo = i0 - win  # the window's first index (before the wrap)
            if lo >= 0 and i0 + win < n:
                wx, wy = xs[lo : i0 + win + 1], ys[lo : i0 + win + 1]
            else:
                idx = [(i0 + o) % n for o in range(-win, win + 1)]
                wx, wy = [xs[i] for i in idx], [ys[i] for i in idx]
            best, k, i = math.inf, 0, 0
            for px, py in zip(wx, wy):
                dx, dy = px - x, py - y
                d2 = dx * dx + dy * dy
                if d2 < best:
                    best, k = d2, i
                i += 1
            if 0 < k < 2 * win:
                break
            if attempt < 2:
                i0 = (lo + k) % n  # at the window edge: slide the window and look again
            else:  # the car jumped (reset, teleport): start from the global projection
                s0, _ = self.track.to_frenet(np.array([x, y]))
                i0 = int(round(float(s0) / self.step)) % n
        j = (lo + k) % n  # the window searched last
        # Project onto the chord after j, or the one before it when the point is behind j.
        xy = self._xy_list
        jn = (j + 1) % n
        ax, ay = xy[j]
        tx, ty = xy[jn][0] - ax, xy[jn][1] - ay
        seg2 = tx * tx + ty * ty
        t = ((x - ax) * tx + (y - ay) * ty) / seg2
        if t < 0.0:
            jn = j
            j = (j - 1) % n
            ax, ay = xy[j]
            tx, ty = xy[jn][0] - ax, xy[jn][1] - ay
            seg2 = tx * tx + ty * ty
            t = ((x - ax) * tx + (y - ay) * ty) / seg2
        t = min(max(t, 0.0), 1.0)
        e = (tx * (y - ay) - ty * (x - ax)) / math.sqrt(seg2)
        s = (j * self.step + t * self.step) % self.length
        hd, ka, wl, wr = self._heading_list, self._kappa_list, self._wl_list, self._wr_list
        h0 = hd[j]
        h1 = hd[jn] if jn != 0 else hd[0] + self._turn
        return FrenetPoint(
            s=s,
            e=e,
            heading=h0 + t * (h1 - h0),
            kappa=ka[j] + t * (ka[jn] - ka[j]),
            w_left=wl[j] + t * (wl[jn] - wl[j]),
            w_right=wr[j] + t * (wr[jn] - wr[j]),
        )


