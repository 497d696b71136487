"""Seeded procedural generator of closed racing tracks.

Method (one attempt):

1. Draw ``n`` control points around the origin at angles ``2 pi k / n`` (jittered) and radii
   ``1 +- radius_jitter`` (a star-shaped polygon, so the loop winds once counter-clockwise).
2. Fit a periodic cubic spline through them (chord-length parameter): the centerline is C2, so
   its curvature is continuous.
3. The shape has a fixed ratio ``rho = R_min / L`` of smallest radius to length. Scaling by a
   factor changes both together, so the set of lengths that give the asked turn class
   (``R_min`` in ``[r_lo, r_hi]``) and a length in ``length_range_m`` is an interval; the
   length is drawn uniformly from it (no interval: reject the attempt).
4. Reject the shape when two parts of the track that do not belong to one turn come closer
   than ``width + min_clearance_m`` (walls would touch), then build the :class:`Track` and run
   :func:`~mjrace.tracks.validate.validate_track` with the class's minimum radius.

Clockwise tracks are the same construction driven in reverse order. The start/finish line
(``s = 0``) is put at the straightest place. Everything is drawn from one
``numpy.random.Generator`` seeded by ``(seed, direction, turns)``, so a given triple always gives
the same track and the cw and ccw tracks of one seed are different shapes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from mjrace.errors import TrackError
from mjrace.tracks.track import Track
from mjrace.tracks.validate import validate_track

DIRECTIONS = ("ccw", "cw")
TURN_CLASSES = ("moderate", "steep")


@dataclass(frozen=True)
class GeneratorConfig:
    """Parameters of :func:`generate_track`.

    Defaults reproduce the paper's training tracks for its 'h2h' car (wheelbase 0.625 m, top
    speed about 20 m/s, lateral grip about 2 g): 7 m wide, 130-300 m long.

    Attributes:
        width_m: total road width (split equally left and right of the centerline), metres.
        length_range_m: (min, max) centerline length in metres.
        point_spacing_m: spacing of the output centerline points (what a TUM CSV stores).
        n_control_moderate: (min, max) number of control points of a moderate track.
        n_control_steep: (min, max) number of control points of a steep track (more points give
            more, tighter turns).
        radius_jitter_moderate: relative jitter of the control-point radii, moderate tracks.
        radius_jitter_steep: relative jitter of the control-point radii, steep tracks.
        angle_jitter: jitter of the control-point angles as a fraction of their spacing.
        moderate_min_radius_m: smallest centerline radius allowed on a moderate track.
        moderate_max_radius_m: the tightest turn of a moderate track is at most this radius (so
            a moderate track still has real turns, not a near circle).
        steep_min_radius_m: smallest centerline radius allowed on a steep track (the h2h car
            turns on about 1.5 m; 4 m keeps the inner boundary of a 7 m road from folding).
        steep_max_radius_m: a steep track has at least one turn at most this tight.
        min_clearance_m: extra gap beyond the road width between two parts of the track that
            do not belong to one turn (room for the walls on both).
        point_samples: samples of the candidate spline used for length, curvature and
            clearance.
        max_attempts: attempts before giving up (raises TrackError; never reached in practice).
        elevation_amplitude_m: peak elevation change: z stays within +-this many metres; 0 gives
            a flat track.
        elevation_harmonics: number of sine harmonics of the (periodic) elevation profile.
        max_grade: steepest slope of the elevation profile, rise over run (0.12: 12 %). A
            profile steeper than this (short tracks, large amplitudes) is flattened to it, so
            the amplitude is then an upper bound, whatever the track's length.
        bank_max_rad: banking in the tightest turn (raised outer edge), radians; banking is
            proportional to the curvature. 0 gives no banking.
    """

    width_m: float = 7.0
    length_range_m: tuple[float, float] = (130.0, 300.0)
    point_spacing_m: float = 1.0
    n_control_moderate: tuple[int, int] = (6, 10)
    n_control_steep: tuple[int, int] = (9, 14)
    radius_jitter_moderate: float = 0.3
    radius_jitter_steep: float = 0.45
    angle_jitter: float = 0.35
    moderate_min_radius_m: float = 12.0
    moderate_max_radius_m: float = 40.0
    steep_min_radius_m: float = 4.5
    steep_max_radius_m: float = 9.0
    min_clearance_m: float = 4.0
    point_samples: int = 1200
    max_attempts: int = 2000
    elevation_amplitude_m: float = 0.0
    elevation_harmonics: int = 3
    max_grade: float = 0.12
    bank_max_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.elevation_amplitude_m) and self.elevation_amplitude_m >= 0):
            raise TrackError(f"elevation_amplitude_m must be finite and >= 0, got {self.elevation_amplitude_m}")
        if not (0.0 < self.max_grade <= 1.0):
            raise TrackError(f"max_grade must be in (0, 1] (rise over run), got {self.max_grade}")
        if not (0.0 <= self.bank_max_rad < math.radians(45.0)):
            raise TrackError(f"bank_max_rad must be in [0, 45 degrees), got {self.bank_max_rad}")

    def radius_range(self, turns: str) -> tuple[float, float]:
        """``(min, max)`` of the smallest centerline radius for a turn class."""
        if turns == "moderate":
            return self.moderate_min_radius_m, self.moderate_max_radius_m
        if turns == "steep":
            return self.steep_min_radius_m, self.steep_max_radius_m
        raise TrackError(f"unknown turn class {turns!r}; valid: {', '.join(TURN_CLASSES)}")


def _seed_sequence(seed: int, direction: str, turns: str) -> np.random.Generator:
    return np.random.default_rng(
        [int(seed), DIRECTIONS.index(direction), TURN_CLASSES.index(turns), 0x7AC]
    )


def _candidate(rng: np.random.Generator, cfg: GeneratorConfig, turns: str):
    lo, hi = cfg.n_control_moderate if turns == "moderate" else cfg.n_control_steep
    jitter = cfg.radius_jitter_moderate if turns == "moderate" else cfg.radius_jitter_steep
    n = int(rng.integers(lo, hi + 1))
    ang = 2 * np.pi * (np.arange(n) + cfg.angle_jitter * rng.uniform(-0.5, 0.5, n)) / n
    rad = 1.0 + jitter * rng.uniform(-1.0, 1.0, n)
    ctrl = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    seg = np.linalg.norm(np.diff(np.vstack([ctrl, ctrl[:1]]), axis=0), axis=1)
    u = np.concatenate([[0.0], np.cumsum(seg)])
    spline = CubicSpline(u, np.vstack([ctrl, ctrl[:1]]), bc_type="periodic", axis=0)
    uu = np.linspace(0.0, u[-1], cfg.point_samples, endpoint=False)
    d1 = spline(uu, 1)
    d2 = spline(uu, 2)
    speed = np.linalg.norm(d1, axis=1)
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
    du = u[-1] / cfg.point_samples
    s = np.concatenate([[0.0], np.cumsum(speed * du)])
    return spline, uu, s, kappa, u[-1]


def _clear(xy: np.ndarray, s: np.ndarray, length: float, d_req: float) -> bool:
    """No two points closer than ``d_req`` unless they are on one turn (arc <= pi/2 d_req)."""
    pairs = cKDTree(xy).query_pairs(d_req, output_type="ndarray")
    if len(pairs) == 0:
        return True
    arc = np.abs(s[pairs[:, 0]] - s[pairs[:, 1]])
    arc = np.minimum(arc, length - arc)
    return bool(np.all(arc <= 0.5 * np.pi * d_req))


def generate_track(
    seed: int,
    direction: str = "ccw",
    turns: str = "moderate",
    config: GeneratorConfig | None = None,
    name: str | None = None,
) -> Track:
    """Generate a valid closed track, deterministically from ``(seed, direction, turns)``.

    Args:
        seed: any non-negative integer.
        direction: ``"ccw"`` (mostly left turns) or ``"cw"``.
        turns: ``"moderate"`` or ``"steep"``, by the smallest radius (see GeneratorConfig).
        config: generator parameters.
        name: track name (default ``gen-{direction}-{turns}-{seed}``).

    Raises:
        TrackError: bad arguments, or no valid track within ``max_attempts``.
    """
    cfg = config or GeneratorConfig()
    if direction not in DIRECTIONS:
        raise TrackError(f"unknown direction {direction!r}; valid: {', '.join(DIRECTIONS)}")
    r_lo, r_hi = cfg.radius_range(turns)
    if int(seed) < 0:
        raise TrackError(f"seed must be non-negative, got {seed}")
    name = name or f"gen-{direction}-{turns}-{seed}"
    rng = _seed_sequence(seed, direction, turns)
    half = 0.5 * cfg.width_m
    l_lo, l_hi = cfg.length_range_m
    for _ in range(cfg.max_attempts):
        spline, uu, s_unit, kappa, period = _candidate(rng, cfg, turns)
        length_unit = s_unit[-1]
        rho = (1.0 / np.max(np.abs(kappa))) / length_unit
        lo = max(l_lo, r_lo / rho)
        hi = min(l_hi, r_hi / rho)
        if lo > hi:
            continue
        length = float(rng.uniform(lo, hi))
        scale = length / length_unit
        xy = spline(uu) * scale
        s = s_unit[:-1] * scale
        if not _clear(xy, s, length, cfg.width_m + cfg.min_clearance_m):
            continue
        # Output points evenly spaced in arc length, starting at the straightest place.
        n_out = max(8, int(round(length / cfg.point_spacing_m)))
        k_s = np.convolve(np.abs(np.concatenate([kappa[-25:], kappa, kappa[:25]])),
                          np.ones(51) / 51, mode="valid")
        s0 = s[int(np.argmin(k_s))]
        s_out = np.mod(s0 + np.linspace(0.0, length, n_out, endpoint=False), length)
        u_out = np.interp(s_out, np.append(s, length), np.append(uu, period))
        pts = spline(u_out) * scale
        k_out = np.interp(s_out, np.append(s, length), np.append(kappa, kappa[0])) / scale
        if direction == "cw":
            pts = pts[::-1]
            k_out = -k_out[::-1]
            pts = np.roll(pts, 1, axis=0)  # keep the start point first
            k_out = np.roll(k_out, 1)
        z = bank = None
        if cfg.elevation_amplitude_m > 0:
            sp = np.linspace(0.0, 1.0, n_out, endpoint=False)
            z = np.zeros(n_out)
            for h in range(1, cfg.elevation_harmonics + 1):
                z += rng.normal() / h * np.sin(2 * np.pi * h * sp + rng.uniform(0, 2 * np.pi))
            z *= cfg.elevation_amplitude_m / max(np.max(np.abs(z)), 1e-9)
            z *= min(1.0, cfg.max_grade / max(profile_grade(z, length), 1e-12))
        if cfg.bank_max_rad > 0:
            bank = -cfg.bank_max_rad * k_out / np.max(np.abs(k_out))
        try:
            track = Track(pts, half, half, z=z, bank=bank, name=name)
            if z is not None:  # the spline between the samples may be a little steeper
                fine = track.elevation(np.linspace(0.0, track.length, 8 * n_out, endpoint=False))
                grade = profile_grade(fine, track.length)
                if grade > cfg.max_grade:
                    z = z * (cfg.max_grade / grade)
                    track = Track(pts, half, half, z=z, bank=bank, name=name)
            if bank is not None:  # and the banking a little higher than the samples
                top = float(np.max(np.abs(track.banking(np.linspace(0.0, track.length, 8 * n_out)))))
                if top > cfg.bank_max_rad:
                    bank = bank * (cfg.bank_max_rad / top)
                    track = Track(pts, half, half, z=z, bank=bank, name=name)
            validate_track(track, min_radius=r_lo)
        except TrackError:
            continue
        if track.min_radius() > r_hi or track.direction != direction:
            continue
        return track
    raise TrackError(
        f"no valid {direction} {turns} track for seed {seed} in {cfg.max_attempts} attempts"
    )


def profile_grade(z: np.ndarray, length: float) -> float:
    """Steepest slope (rise over run) of a closed elevation profile sampled evenly over
    ``length`` metres (central differences, wrapping around)."""
    ds = length / len(z)
    return float(np.max(np.abs(np.roll(z, -1) - np.roll(z, 1))) / (2.0 * ds))


def oval_track(
    semi_major_m: float = 45.0, semi_minor_m: float = 25.0, width_m: float = 7.0,
    n_points: int = 200, name: str = "oval",
) -> Track:
    """An elliptical ccw oval (continuous curvature; smallest radius ``b^2 / a``)."""
    t = np.linspace(0.0, 2 * np.pi, n_points, endpoint=False) - 0.5 * np.pi
    xy = np.stack([semi_major_m * np.cos(t), semi_minor_m * np.sin(t)], axis=1)
    return Track(xy, 0.5 * width_m, 0.5 * width_m, name=name)
