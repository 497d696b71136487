"""The grade, banking and vertical curvature under a line on a track with elevation or banking
(the :class:`~mjrace.raceline.speed_profile.Terrain` of its speed profile).

The line lives on the plan (x, y); its height profile is the road surface under it
(:meth:`~mjrace.tracks.track.Track.surface_frames` at the line's Frenet coordinates, projected
with the line's heading so that a line across a bridge stays on its own branch). Grade and
vertical curvature are finite differences of that profile along the line's arc length (periodic:
the line is closed); the banking is the road's at the line's centerline arc length.
"""

from __future__ import annotations

import numpy as np

from mjrace.raceline.speed_profile import Terrain
from mjrace.tracks.track import Track


def terrain_along(
    track: Track, xy: np.ndarray, psi: np.ndarray, s: np.ndarray, length: float,
    min_load_fraction: float = Terrain.min_load_fraction,
) -> Terrain | None:  # fmt: skip
    """The terrain at the points ``xy`` ``(N, 2)`` (heading ``psi``, arc length ``s`` along a
    closed line of length ``length``) of ``track``; ``None`` on a flat track (the flat speed
    profile, bit for bit)."""
    if track.is_flat:
        return None
    s_c, e = track.to_frenet(np.asarray(xy, dtype=float), yaw=np.asarray(psi, dtype=float))
    s_c, e = np.ravel(s_c), np.ravel(e)
    z = track.surface_frames(s_c, e)[0][:, 2]
    s = np.asarray(s, dtype=float)
    h_next = np.diff(np.append(s, length))  # from point i to i + 1 (the last to the first)
    h_prev = np.roll(h_next, 1)
    z_next, z_prev = np.roll(z, -1), np.roll(z, 1)
    # non-uniform central differences
    dz = (h_prev**2 * z_next - h_next**2 * z_prev + (h_next**2 - h_prev**2) * z) / (
        h_prev * h_next * (h_prev + h_next))
    d2z = 2.0 * (h_prev * z_next - (h_prev + h_next) * z + h_next * z_prev) / (
        h_prev * h_next * (h_prev + h_next))
    grade = np.arctan(dz)
    kappa_v = d2z / (1.0 + dz * dz) ** 1.5
    return Terrain(grade, np.asarray(track.banking(s_c), dtype=float), kappa_v, min_load_fraction)
