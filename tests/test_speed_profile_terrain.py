"""The speed profile on a road with grade, banking and crests (mjrace.raceline.speed_profile)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjrace.raceline import GGV, compute_raceline, speed_profile
from mjrace.raceline.speed_profile import GRAVITY, Terrain
from mjrace.raceline.terrain import terrain_along
from mjrace.tracks.generator import GeneratorConfig, generate_track
from mjrace.tracks.registry import load_track
from mjrace.vehicle import load_car


def _terrain(n: int, grade: float = 0.0, bank: float = 0.0, kappa_v: float = 0.0) -> Terrain:
    return Terrain(np.full(n, grade), np.full(n, bank), np.full(n, kappa_v))


def test_level_terrain_is_the_flat_profile() -> None:
    s = np.arange(0.0, 200.0, 0.5)
    kappa = 0.05 * np.sin(2 * np.pi * s / 200.0) ** 3
    ggv = GGV.flat(8.0, 5.0, v_max=25.0, a_brake=9.0)
    flat, _ = speed_profile(s, kappa, ggv)
    level, _ = speed_profile(s, kappa, ggv, terrain=_terrain(len(s)))
    assert np.allclose(level, flat, rtol=0, atol=1e-9) and flat.min() < 15.0


@pytest.mark.parametrize("bank_deg", [-8.0, 0.0, 8.0])
def test_banking_on_a_circle(bank_deg: float) -> None:
    """On a left-hand circle the tires give v^2 kappa cos(phi) + g sin(phi): banked into the
    turn (right edge higher, phi < 0) the corner is faster, banked the wrong way slower."""
    radius, a_lat = 20.0, 8.0
    s = np.arange(0.0, 2 * np.pi * radius, 0.5)
    phi = math.radians(bank_deg)
    v, _ = speed_profile(s, np.full_like(s, 1 / radius), GGV.flat(a_lat, 5.0, v_max=100.0),
                         terrain=_terrain(len(s), bank=phi))  # fmt: skip
    expected = math.sqrt((a_lat - GRAVITY * math.sin(phi)) * radius / math.cos(phi))
    assert np.allclose(v, expected, rtol=1e-6)


def test_climbing_and_descending_a_straight() -> None:
    s = np.arange(0.0, 100.0, 0.5)
    ggv = GGV.flat(10.0, 4.0, v_max=1000.0, a_brake=8.0)
    kappa = np.zeros_like(s)
    for grade, sign in ((0.1, -1.0), (-0.1, 1.0)):
        v, _ = speed_profile(s, kappa, ggv, closed=False, v_start=0.0, terrain=_terrain(len(s), grade=grade))
        a = 4.0 + sign * GRAVITY * math.sin(abs(grade))  # gravity along the road
        assert np.allclose(v[-1], math.sqrt(2 * a * s[-1]), rtol=1e-6)


def test_a_crest_caps_the_speed_where_the_car_would_leave_the_road() -> None:
    s = np.arange(0.0, 100.0, 0.5)
    ggv = GGV.flat(10.0, 4.0, v_max=40.0, a_brake=8.0)
    kappa_v = np.where((s > 40) & (s < 60), -0.02, 0.0)  # a 50 m crest radius
    terrain = Terrain(np.zeros_like(s), np.zeros_like(s), kappa_v, min_load_fraction=0.3)
    v, _ = speed_profile(s, np.zeros_like(s), ggv, terrain=terrain)
    top = math.sqrt(0.7 * GRAVITY / 0.02)  # g - v^2 / R >= 0.3 g
    assert np.allclose(v[(s > 41) & (s < 59)], top, rtol=1e-6) and v.max() > top + 5.0


def test_racing_line_of_a_banked_track_corners_faster_and_flat_lines_are_unchanged() -> None:
    car = load_car("h2h")
    flat = load_track("test-0")
    line = compute_raceline(flat, car=car)
    assert terrain_along(flat, line.xy, line.psi, line.s, line.path.length) is None
    # generated banking raises the outer edge: the corners of the 3-D line are faster
    tr = generate_track(31, "cw", "moderate", GeneratorConfig(elevation_amplitude_m=2.0,
                                                              bank_max_rad=math.radians(6.0)))  # fmt: skip
    line3 = compute_raceline(tr, car=car)
    plain, _ = speed_profile(line3.s, line3.kappa, line3.ggv, length=line3.path.length)
    terrain = terrain_along(tr, line3.xy, line3.psi, line3.s, line3.path.length)
    assert terrain is not None and np.degrees(np.abs(terrain.bank).max()) > 5.5
    corner = np.argmin(plain)
    assert line3.vx[corner] > plain[corner] + 0.1
    assert line3.lap_time < float(np.sum(2 * np.diff(np.append(line3.s, line3.path.length))
                                         / (plain + np.roll(plain, -1))))  # fmt: skip
