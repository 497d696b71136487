"""Procedural generator: valid tracks of the asked class, deterministic, Frenet accuracy."""

from __future__ import annotations

import numpy as np
import pytest

from mjrace.errors import TrackError
from mjrace.tracks.generator import GeneratorConfig, generate_track
from mjrace.tracks.io import read_tum, write_tum
from mjrace.tracks.validate import validate_track

CFG = GeneratorConfig()


def _check(tr, direction, turns):
    assert tr.direction == direction
    r_lo, r_hi = CFG.radius_range(turns)
    r = tr.min_radius()
    assert r_lo <= r <= r_hi
    lo, hi = CFG.length_range_m
    assert lo - 1 <= tr.length <= hi + 1
    validate_track(tr, min_radius=r_lo)
    # continuous curvature: the change between 5 cm samples stays small
    s = np.linspace(0.0, tr.length, int(tr.length / 0.05), endpoint=False)
    k = tr.curvature(s)
    assert np.max(np.abs(np.diff(np.append(k, k[0])))) < 0.02
    wl, wr = tr.width_left(s), tr.width_right(s)
    assert np.allclose(wl + wr, CFG.width_m)


def _run(seeds):
    for direction in ("cw", "ccw"):
        for turns in ("moderate", "steep"):
            for seed in seeds:
                _check(generate_track(seed, direction, turns), direction, turns)


def test_40_seeds_per_class_are_valid():
    _run(range(40))


@pytest.mark.slow
def test_200_seeds_per_class_are_valid():
    _run(range(200))


def test_same_seed_same_file_and_different_seeds_differ(tmp_path):
    a = write_tum(generate_track(7, "cw", "steep"), tmp_path / "a.csv").read_bytes()
    b = write_tum(generate_track(7, "cw", "steep"), tmp_path / "b.csv").read_bytes()
    c = write_tum(generate_track(8, "cw", "steep"), tmp_path / "c.csv").read_bytes()
    d = write_tum(generate_track(7, "ccw", "steep"), tmp_path / "d.csv").read_bytes()
    assert a == b
    assert a != c and a != d


def test_classes_are_separated_by_min_radius():
    steep = [generate_track(i, "ccw", "steep").min_radius() for i in range(10)]
    moderate = [generate_track(i, "ccw", "moderate").min_radius() for i in range(10)]
    assert max(steep) < min(moderate)
    assert min(steep) >= 4.0 and min(moderate) >= 12.0


def test_frenet_round_trip_under_1mm():
    tr = generate_track(3, "cw", "steep")
    rng = np.random.default_rng(0)
    s = rng.uniform(0, tr.length, 5000)
    e = rng.uniform(-3.4, 3.4, 5000)
    s2, e2 = tr.to_frenet(tr.to_cartesian(s, e))
    ds = np.abs(tr.progress_delta(s2, s))
    assert ds.max() < 1e-3 and np.abs(e2 - e).max() < 1e-3


def test_elevation_and_banking_profiles(tmp_path):
    cfg = GeneratorConfig(elevation_amplitude_m=2.0, bank_max_rad=0.15)
    tr = generate_track(1, "ccw", "moderate", cfg)
    s = tr.sample(0.5)
    assert 1.5 < np.max(np.abs(tr.elevation(s))) <= 2.05
    b = tr.banking(s)
    k = tr.curvature(s)
    assert np.max(np.abs(b)) == pytest.approx(0.15, abs=0.01)
    # banked into the turns: the outer edge is higher (bank opposite in sign to kappa)
    big = np.abs(k) > 0.5 * np.max(np.abs(k))
    assert np.all(np.sign(b[big]) == -np.sign(k[big]))
    back = read_tum(write_tum(tr, tmp_path / "elev.csv"))
    assert np.max(np.abs(back.elevation(s) - tr.elevation(s))) < 1e-3
    assert np.max(np.abs(back.banking(s) - tr.banking(s))) < 1e-4


def test_bad_arguments_raise_track_error():
    with pytest.raises(TrackError, match="direction"):
        generate_track(0, "sideways")
    with pytest.raises(TrackError, match="turn class"):
        generate_track(0, "cw", "wild")
    with pytest.raises(TrackError, match="seed"):
        generate_track(-1)


def test_fast_scalar_frenet_matches_under_1mm():
    tr = generate_track(5, "ccw", "steep")
    rng = np.random.default_rng(3)
    s = rng.uniform(0, tr.length, 400)
    e = rng.uniform(-3.4, 3.4, 400)
    xy = tr.to_cartesian(s, e)
    for (x, y), si, ei in zip(xy, s, e):
        for hint in (si + 0.5, si - 5.0):
            s2, e2 = tr.project_near(float(x), float(y), hint)
            assert abs(tr.progress_delta(s2, si)) < 1e-3 and abs(e2 - ei) < 1e-3


def _grade(track) -> float:
    from mjrace.tracks.generator import profile_grade

    s = np.linspace(0.0, track.length, 4000, endpoint=False)
    return profile_grade(track.elevation(s), track.length)


def test_cli_generates_elevation_and_banking_within_their_bounds(tmp_path):
    import json
    import subprocess
    import sys

    def generate(name: str, *extra: str) -> tuple[dict, object]:
        out = tmp_path / name
        res = subprocess.run([sys.executable, "-m", "mjrace", "track", "generate", "--seed", "31",
                              "--out", str(out), *extra], capture_output=True, text=True, check=True)  # fmt: skip
        return json.loads(res.stdout), read_tum(out)

    summary, tr = generate("a.csv", "--elevation", "8", "--banking", "10")
    assert tr.has_elevation and tr.has_banking
    s = np.linspace(0.0, tr.length, 4000, endpoint=False)
    z, bank = tr.elevation(s), tr.banking(s)
    assert np.max(np.abs(z)) <= 8.0 + 1e-9 and np.ptp(z) > 2.0  # a real profile, within +-8 m
    assert _grade(tr) <= 0.12 + 1e-3  # the default bound, whatever the length (286 m here)
    assert 9.5 <= np.degrees(np.max(np.abs(bank))) <= 10.01  # to the CSV's 1e-6 rad precision
    assert summary["max_grade"] <= 0.1201 and summary["max_bank_deg"] <= 10.0001
    # seeded: the same command gives the same file; a flat command gives a flat track
    generate("b.csv", "--elevation", "8", "--banking", "10")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    flat_summary, flat = generate("c.csv")
    assert flat.is_flat and flat_summary["max_grade"] == 0.0
    # a stricter grade flattens the profile further
    _, gentle = generate("d.csv", "--elevation", "8", "--max-grade", "0.04")
    assert _grade(gentle) <= 0.04 + 1e-3


def test_the_registry_groups_stay_flat():
    from mjrace.tracks.registry import get_track, track_names

    for name in track_names("test") + track_names("val") + track_names("paper16")[:4]:
        assert get_track(name).is_flat, name


def test_generator_config_rejects_impossible_bounds():
    with pytest.raises(TrackError, match="max_grade"):
        GeneratorConfig(max_grade=0.0)
    with pytest.raises(TrackError, match="elevation_amplitude_m"):
        GeneratorConfig(elevation_amplitude_m=float("nan"))
    with pytest.raises(TrackError, match="bank_max_rad"):
        GeneratorConfig(bank_max_rad=1.0)
