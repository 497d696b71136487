"""Registry: the paper's 16 training tracks, held-out test tracks, name/path loading, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mjrace.cli import main
from mjrace.errors import UnknownNameError
from mjrace.resources import TRACKS_DIR
from mjrace.tracks.generator import GeneratorConfig
from mjrace.tracks.io import read_tum
from mjrace.tracks.registry import (
    SPECS,
    check_disjoint,
    get_track,
    load_track,
    track_names,
    training_seeds,
)

ASSETS = TRACKS_DIR


def test_paper16_composition():
    names = track_names("paper16")
    assert len(names) == 16 and len(set(names)) == 16
    cfg = GeneratorConfig()
    for direction in ("cw", "ccw"):
        side = [n for n in names if n.startswith(f"paper16-{direction}-")]
        assert len(side) == 8
        for turns in ("steep", "moderate"):
            group = [n for n in side if f"-{turns}-" in n]
            assert len(group) == 4
            for n in group:
                tr = get_track(n)
                assert tr.direction == direction
                lo, hi = cfg.radius_range(turns)
                assert lo <= tr.min_radius() <= hi


def test_test_tracks_are_never_training_tracks():
    check_disjoint()
    tests = track_names("test")
    assert len(tests) >= 2
    train = set(track_names("paper16"))
    assert not set(tests) & train
    assert not {(SPECS[n].seed, SPECS[n].direction, SPECS[n].turns) for n in tests} & training_seeds()
    # and they are geometrically different from every training track
    for t in tests:
        a = get_track(t)
        for n in train:
            b = get_track(n)
            assert abs(a.length - b.length) > 0.5 or not np.allclose(a.points[:5], b.points[:5])


def test_validation_tracks_are_neither_training_nor_test_tracks(monkeypatch):
    """The 'val' group (checkpoint selection) covers every (direction, turns) class once, with
    seeds of its own range, and check_disjoint guards it."""
    from mjrace.errors import TrackError
    from mjrace.tracks import registry

    val = track_names("val")
    assert val == ["val-0", "val-1", "val-2", "val-3"]
    assert {(SPECS[n].direction, SPECS[n].turns) for n in val} == {
        (d, t) for d in ("cw", "ccw") for t in ("steep", "moderate")}
    assert all(registry.VAL_SEED_BASE <= SPECS[n].seed < registry.TEST_SEED_BASE for n in val)
    cfg = GeneratorConfig()
    for n in val:
        tr = get_track(n)
        assert tr.direction == SPECS[n].direction
        lo, hi = cfg.radius_range(SPECS[n].turns)
        assert lo <= tr.min_radius() <= hi
    bad = dict(SPECS, **{"val-9": registry.TrackSpec("val-9", "val", registry.TEST_SEED_BASE, "cw", "steep")})
    monkeypatch.setattr(registry, "SPECS", bad)
    with pytest.raises(TrackError, match="val-9"):
        check_disjoint()  # a validation seed in the test range


def test_cache_and_unknown_names(tmp_path):
    assert get_track("paper16-cw-steep-0") is get_track("paper16-cw-steep-0")
    with pytest.raises(UnknownNameError, match="paper16-cw-steep-0.*test-0") as info:
        get_track("paper99")
    assert "valid names" in str(info.value)
    with pytest.raises(UnknownNameError):
        load_track("no-such-track")
    with pytest.raises(UnknownNameError, match="groups"):
        track_names("nope")


def test_load_track_name_path_and_scale():
    a = load_track("test-0")
    b = load_track(ASSETS / "test-0.csv")
    assert b.length == pytest.approx(a.length, abs=1e-2)
    half = load_track("test-0", scale=0.5)
    assert half.length == pytest.approx(0.5 * a.length, rel=1e-6)


@pytest.mark.parametrize("name", ["test-0", "test-1", "test-2", "oval"])
def test_shipped_csvs_match_the_registry(name):
    shipped = read_tum(ASSETS / f"{name}.csv")
    reg = get_track(name)
    assert len(shipped.points) == len(reg.points)
    assert np.max(np.abs(shipped.points - reg.points)) < 1e-5


def test_cli_generate_check_mjcf_show_list(tmp_path, capsys):
    csv = tmp_path / "g.csv"
    png = tmp_path / "g.png"
    assert main(["track", "generate", "--seed", "4", "--direction", "cw", "--turns", "steep",
                 "--out", str(csv), "--png", str(png)]) == 0
    capsys.readouterr()
    assert csv.exists() and png.stat().st_size > 5000
    assert main(["track", "check", str(csv), "--scale", "2"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert {"length_m", "min_radius_m", "min_width_m", "max_width_m", "direction",
            "n_points"} <= set(info)
    assert info["direction"] == "cw" and info["min_width_m"] == pytest.approx(14.0, abs=1e-3)
    assert main(["track", "mjcf", str(csv), "--out", str(tmp_path / "mj")]) == 0
    assert (tmp_path / "mj" / "track.xml").exists()
    capsys.readouterr()
    assert main(["track", "show", "paper16-cw-steep-0", "--png", str(tmp_path / "s.png")]) == 0
    assert (tmp_path / "s.png").exists()
    capsys.readouterr()
    assert main(["track", "list"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len([r for r in rows if r["group"] == "paper16"]) == 16
    assert main(["track", "check", "bogus-name"]) == 2
    assert "valid names" in capsys.readouterr().err


@pytest.mark.slow
def test_real_tracks_read_and_build(tmp_path):
    """Uses the development copies of TUM tracks when present (never shipped)."""
    import mujoco

    from mjrace.tracks.mjcf import export_track_mjcf

    root = Path("/work/shared/tracks")
    files = sorted(root.glob("*.csv")) if root.exists() else []
    files = [f for f in files if "raceline" not in f.name]
    if not files:
        pytest.skip("no development copies of real tracks on this machine")
    for f in files:
        tr = read_tum(f)
        assert tr.length > 1000
        m = mujoco.MjModel.from_xml_path(str(export_track_mjcf(tr, tmp_path / f.stem)))
        assert m.ngeom > 100
        small = read_tum(f, scale=0.1)
        assert small.length == pytest.approx(0.1 * tr.length, rel=1e-6)
