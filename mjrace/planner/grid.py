"""Lane grids as the discrete game sees them: the protocol, an array grid, and an oval for tests.

A real track's grid comes from :func:`mjrace.raceline.lanes.make_lane_grid`; the game only needs
the attributes of :class:`LaneGridLike`. Lane index 0 is the rightmost lane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from mjrace.errors import ConfigError

# --------------------------------------------------------------------------------------------
# Inputs


@runtime_checkable
class LaneGridLike(Protocol):
    """What the game needs from a lane grid (``mjrace.raceline.lanes.LaneGrid`` has these).

    ``K`` checkpoints on a closed loop, ``L`` lanes per checkpoint.
    """

    checkpoint_s: np.ndarray
    """(K,) arc length of each checkpoint along the centerline, increasing, in [0, length)."""
    track_length: float
    """Length of the closed centerline (m)."""
    lane_offsets: np.ndarray
    """(K, L) lateral offsets of the lane centres (m, e > 0 left), increasing along L."""
    lane_edges: np.ndarray
    """(K, L + 1) lateral offsets of the lane boundaries (m)."""
    lane_xy: np.ndarray
    """(K, L, 2) world position of each lane centre at each checkpoint (m)."""
    optimal_lane: np.ndarray
    """(K,) index of the lane the racing line crosses each checkpoint in."""
    raceline_speed: np.ndarray
    """(K,) racing-line speed at each checkpoint (m/s)."""
    is_straight: np.ndarray
    """(K,) True where the track is straight at the checkpoint."""


@dataclass
class ArrayLaneGrid:
    """A plain-array lane grid (for tests, benchmarks, or a grid built by hand).

    Attributes mirror :class:`LaneGridLike`; ``kappa`` (centerline curvature at each
    checkpoint, 1/m, + left) is optional: when given, lane curvature is ``kappa / (1 - kappa e)``;
    otherwise the game estimates it from ``lane_xy`` (circle through three neighbours).
    """

    checkpoint_s: np.ndarray
    track_length: float
    lane_offsets: np.ndarray
    lane_edges: np.ndarray
    lane_xy: np.ndarray
    optimal_lane: np.ndarray
    raceline_speed: np.ndarray
    is_straight: np.ndarray
    kappa: np.ndarray | None = None


def oval_lane_grid(
    length: float = 200.0,
    radius: float = 20.0,
    n_checkpoints: int = 40,
    n_lanes: int = 5,
    width: float = 10.0,
    a_lat: float = 15.0,
    v_max: float = 20.0,
) -> ArrayLaneGrid:
    """A synthetic counter-clockwise oval (two straights, two half circles) with its lanes.

    The optimal lane is a hand-made racing line: the outermost lane (0, right) on the straights,
    moving to the innermost lane (``L - 1``) at the apex of each half circle, one lane per
    checkpoint at most; the racing-line speed is ``sqrt(a_lat / kappa)`` on that path, capped
    at ``v_max``. Meant for tests and benchmarks, where it stands in for a real track's grid.
    """
    straight = 0.5 * (length - 2.0 * math.pi * radius)
    if straight <= 0.0:
        raise ConfigError(f"oval: length {length} m too short for radius {radius} m")
    K, L = int(n_checkpoints), int(n_lanes)
    s = np.arange(K) * (length / K)
    # Centerline: straight along +x from (0, -R), half circle around (straight, 0), back along -x.
    xy = np.zeros((K, 2))
    tan = np.zeros((K, 2))
    kappa = np.zeros(K)
    phase = np.zeros(K)  # 0 on straights, angle into the half circle in [0, pi] on arcs
    bounds = [straight, straight + math.pi * radius, 2 * straight + math.pi * radius]
    for i, si in enumerate(s):
        if si < bounds[0]:
            xy[i] = (si, -radius)
            tan[i] = (1.0, 0.0)
        elif si < bounds[1]:
            a = (si - bounds[0]) / radius
            xy[i] = (straight + radius * math.sin(a), -radius * math.cos(a))
            tan[i] = (math.cos(a), math.sin(a))
            kappa[i] = 1.0 / radius
            phase[i] = a
        elif si < bounds[2]:
            xy[i] = (straight - (si - bounds[1]), radius)
            tan[i] = (-1.0, 0.0)
        else:
            a = (si - bounds[2]) / radius
            xy[i] = (-radius * math.sin(a), radius * math.cos(a))
            tan[i] = (-math.cos(a), -math.sin(a))
            kappa[i] = 1.0 / radius
            phase[i] = a
    normal = np.stack([-tan[:, 1], tan[:, 0]], axis=1)  # left of travel
    edges1 = np.linspace(-0.5 * width, 0.5 * width, L + 1)
    offsets1 = 0.5 * (edges1[:-1] + edges1[1:])
    offsets = np.tile(offsets1, (K, 1))
    edges = np.tile(edges1, (K, 1))
    lane_xy = xy[:, None, :] + offsets[:, :, None] * normal[:, None, :]
    # Racing line: outermost lane on straights, innermost at the apex (sin profile on arcs).
    target = np.where(kappa > 0, (L - 1) * np.sin(phase), 0.0)
    opt = np.rint(target).astype(int)
    for _ in range(2 * K):  # limit the rate to one lane per checkpoint (forward and back)
        for i in range(K):
            j = (i + 1) % K
            if opt[j] > opt[i] + 1:
                opt[j] = opt[i] + 1
            if opt[i] > opt[j] + 1:
                opt[i] = opt[j] + 1
    e_opt = offsets1[opt]
    kap_lane = np.where(kappa > 0, kappa / np.maximum(1.0 - kappa * e_opt, 1e-6), 0.0)
    with np.errstate(divide="ignore"):
        v = np.where(kap_lane > 0, np.sqrt(a_lat / np.maximum(kap_lane, 1e-12)), v_max)
    v = np.minimum(v, v_max)
    return ArrayLaneGrid(
        checkpoint_s=s,
        track_length=float(length),
        lane_offsets=offsets,
        lane_edges=edges,
        lane_xy=lane_xy,
        optimal_lane=opt,
        raceline_speed=v,
        is_straight=kappa == 0.0,
        kappa=kappa,
    )


