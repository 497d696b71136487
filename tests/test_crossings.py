"""Tracks that cross themselves: the crossing report, the bridge on import, clean-X refusals."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from mjrace.cli import main
from mjrace.errors import TrackError
from mjrace.tracks.crossings import CrossingConfig, crossings_of, find_crossings
from mjrace.tracks.io import read_tum
from mjrace.tracks.registry import get_track


def _figure_eight(path, radius: float = 80.0, squash: float = 1.0, n: int = 400, shift: int = 0):
    """A lemniscate of Gerono (crossing at the origin, 90 degrees when squash = 1), as TUM CSV;
    ``shift`` starts the file that many points later (the crossing away from s = 0)."""
    t = np.roll(np.linspace(0.0, 2 * np.pi, n, endpoint=False), -shift)
    x, y = radius * np.sin(t), squash * radius * np.sin(t) * np.cos(t)
    rows = "\n".join(f"{a:.6f},{b:.6f},4.0,4.0" for a, b in zip(x, y))
    path.write_text("# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + rows + "\n")
    return path


@pytest.mark.parametrize("shift", [0, 37])
def test_flat_figure_eight_gets_one_bridge_at_a_bounded_grade(tmp_path, shift):
    tr = read_tum(_figure_eight(tmp_path / "f8.csv", shift=shift))
    (c,) = find_crossings(tr)
    assert c.angle_deg == pytest.approx(90.0, abs=1.0)
    assert abs(c.s_b - c.s_a) == pytest.approx(tr.length / 2, rel=0.02)  # the two branches
    assert abs(c.separation_m) >= CrossingConfig().clearance_m - 1e-3
    s = np.linspace(0.0, tr.length, 20000, endpoint=False)
    z = tr.elevation(s)
    grade = np.max(np.abs(np.roll(z, -1) - np.roll(z, 1))) / (2 * (s[1] - s[0]))
    assert grade <= 0.06 + 1e-3 and np.min(z) > -1e-3
    # the lower branch stays on the ground over the crossing, the upper one is on the deck
    assert np.max(np.abs(tr.elevation(np.linspace(*c.window_a, 20)))) < 1e-3 or \
        np.max(np.abs(tr.elevation(np.linspace(*c.window_b, 20)))) < 1e-3
    assert any("bridge" in note for note in tr.import_notes)


def test_without_bridges_the_crossing_is_a_clear_error(tmp_path):
    path = _figure_eight(tmp_path / "f8.csv")
    with pytest.raises(TrackError, match=r"crosses itself at s=.* m and s=.* m with 0.00 m of vertical"):
        read_tum(path, bridges=False)


def test_shallow_crossing_is_refused_naming_where(tmp_path):
    path = _figure_eight(tmp_path / "thin.csv", squash=0.15)
    with pytest.raises(TrackError, match=r"meets itself at 1\d.\d degrees, not a clean crossing"):
        read_tum(path)


def test_track_check_reports_the_crossing_and_no_bridges_refuses(tmp_path, capsys):
    path = _figure_eight(tmp_path / "f8.csv")
    assert main(["track", "check", str(path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["crossings"]) == 1 and out["crossings"][0]["bridge"] is True
    assert out["crossings"][0]["separation_m"] >= 4.499 and out["max_grade"] <= 0.0601
    assert main(["track", "check", str(path), "--no-bridges"]) == 2
    assert "crosses itself" in capsys.readouterr().err


def test_tracks_without_crossings_report_none():
    for name in ("test-0", "test-1", "oval"):
        assert find_crossings(get_track(name)) == []


def test_racing_line_on_a_bridged_figure_eight_keeps_to_its_branches(tmp_path):
    from mjrace.raceline import compute_raceline
    from mjrace.raceline.clearance import path_clearance

    tr = read_tum(_figure_eight(tmp_path / "f8.csv"))
    line = compute_raceline(tr, car="formula")
    width = line.width
    # measured branch by branch: the other road, under or over the bridge, is not a boundary
    clear = path_clearance(tr, line.path, 0.1)
    assert clear.min >= 0.5 * width - 0.02
    assert np.max(np.abs(clear.e)) <= 4.0  # every sample projected onto its own branch
    assert 10.0 < line.lap_time < 60.0 and np.all(np.isfinite(line.vx))


def test_projection_with_a_heading_picks_the_branch_the_car_points_along(tmp_path):
    """At the crossing of a bridged figure eight the nearest centerline point can be on the
    other branch; with the car's heading the projection keeps to its own (both branches pass
    through the origin, at right angles)."""
    tr = read_tum(_figure_eight(tmp_path / "f8.csv"))
    c = crossings_of(tr)[0]
    for s_own in (c.s_a, c.s_b):
        for e in (-1.5, 0.0, 1.5):
            p = tr.to_cartesian(s_own + 0.3, e)
            s, e_got = tr.to_frenet(p, yaw=float(tr.heading(s_own + 0.3)))
            assert abs(float(tr.progress_delta(s, s_own + 0.3))) < 1e-3 and abs(float(e_got) - e) < 1e-3
    # away from crossings it is the plain nearest point
    p = tr.to_cartesian(100.0, 1.0)
    assert np.allclose(tr.to_frenet(p, yaw=float(tr.heading(100.0))), tr.to_frenet(p), atol=1e-9)


def test_lqr_laps_the_bridged_figure_eight_over_and_under_the_bridge(tmp_path):
    """``mjrace race --trace`` on a flat figure eight imported with a bridge: the full-size car
    laps it without a wall contact, and the trace passes the crossing at two heights (it
    started on the deck above the grid, and steered for the other branch, before the
    projections took the car's heading)."""
    path = _figure_eight(tmp_path / "f8.csv")
    trace, out = tmp_path / "trace.csv", tmp_path / "race.json"
    assert main(["race", "--track", str(path), "--car", "formula", "--agents", "lqr", "--laps", "1",
                 "--no-progress", "--trace", str(trace), "--json", str(out)]) == 0
    car = json.loads(out.read_text())["cars"][0]
    assert car["end_reason"] == "race_finished" and car["wall_collisions"] == 0
    rows = list(csv.DictReader(trace.open()))
    at_crossing = [float(r["z"]) for r in rows if np.hypot(float(r["x"]), float(r["y"])) < 2.0]
    assert max(at_crossing) - min(at_crossing) > 4.0


def test_the_bridge_has_a_deck_and_pillars_beside_the_road_below(tmp_path):
    import mujoco

    from mjrace.tracks.mjcf import TrackMjcfConfig, add_track_to_spec

    tr = read_tum(_figure_eight(tmp_path / "eight.csv"))
    (c,) = find_crossings(tr)
    spec = mujoco.MjSpec()
    geoms = add_track_to_spec(spec, tr, TrackMjcfConfig(checkpoint_spacing_m=0))
    decks = [g for g in geoms.bridges if "_deck_" in g]
    pillars = [g for g in geoms.bridges if "_pillar_" in g]
    assert len(decks) > 20 and len(pillars) >= 4
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    s_low, win = (c.s_a, c.window_a) if c.separation_m > 0 else (c.s_b, c.window_b)
    s_below = np.linspace(win[0], win[1], 200)
    below = tr.xy(s_below)
    for name in geoms.bridges:  # all visual: nothing for a car to hit
        g = m.geom(name)
        assert g.contype == 0 and g.conaffinity == 0
    tops, bottoms = [], []
    for name in pillars:
        g = m.geom(name)
        x, y, z = d.geom_xpos[g.id]
        # beside the road below, not on it
        assert np.min(np.hypot(below[:, 0] - x, below[:, 1] - y)) > float(tr.width_left(s_low)) + 1.0
        tops.append(z + g.size[2])
        bottoms.append(z - g.size[2])
    # all from the ground plane, the tallest up to the deck over the lower road
    assert np.ptp(bottoms) < 1e-9 and max(tops) > float(tr.elevation(s_low)) + 2.0


def test_a_car_on_the_lower_road_passes_under_everything_of_the_upper_one(tmp_path):
    """Every geom above the lower road's window at the crossing (the upper road's walls, the
    deck) leaves a formula car's height and half a metre free over the lower road; nothing the
    car could hit hangs into its way."""
    import mujoco

    from mjrace import World
    from mjrace.vehicle import load_car

    tr = read_tum(_figure_eight(tmp_path / "eight.csv"))
    (c,) = find_crossings(tr)
    s_low, win = (c.s_a, c.window_a) if c.separation_m > 0 else (c.s_b, c.window_b)
    car = load_car("formula")
    with World(tr, ["formula"]) as w:
        m, d = w.model, w.data
        s = np.linspace(win[0], win[1], 40)
        lower = tr.surface_frames(s, np.zeros_like(s))[0]
        z_road = float(np.max(lower[:, 2]))
        over = 0
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        for g in range(m.ngeom):
            name = m.geom(g).name
            solid = m.geom_contype[g] or m.geom_conaffinity[g] or name.startswith("bridge_")
            if m.geom_bodyid[g] != 0 or m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE or not solid:
                continue  # the cars, the ground, and the visual ribbons drawn on the roads
            # the geom's bounding box in the world: its local AABB's corners, rotated and moved
            centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            pts = d.geom_xpos[g] + (centre + corners * half) @ d.geom_xmat[g].reshape(3, 3).T
            reach = float(tr.width_left(s_low))  # the lower road's half width around its centre
            lo_xy, hi_xy = pts[:, :2].min(axis=0) - reach, pts[:, :2].max(axis=0) + reach
            above = np.all((lower[:, :2] >= lo_xy) & (lower[:, :2] <= hi_xy), axis=1).any()
            if not above or pts[:, 2].max() < z_road + 1.0:
                continue  # beside the lower road, or part of it
            over += 1
            assert pts[:, 2].min() > z_road + car.height + 0.5, name
        assert over > 20  # the upper road's walls and deck are there


def test_a_branch_left_out_of_a_distance_leaves_a_gap_not_a_ray():
    """The other branch's boundary inside a crossing is left out of the clearance as a gap in
    the polyline. Moving its points far away instead made the segment from the last kept point a
    long ray towards them, which passed 0.07 m from Suzuka's line at its crossing: the line found
    no room there (``mjrace raceline Suzuka.csv --width 0.5`` failed)."""
    from mjrace.raceline.clearance import _distance_to_polyline

    bottom = np.column_stack([np.arange(0.0, 11.0), np.zeros(11)])
    top = np.column_stack([np.arange(10.0, -1.0, -1.0), np.full(11, 5.0)])
    poly = np.vstack([bottom, top])  # a closed 10 x 5 rectangle, 1 m vertices
    keep = ~((poly[:, 1] == 0.0) & (poly[:, 0] > 4.0) & (poly[:, 0] < 7.0))  # a gap at x 5-6
    q = np.array([[5.0, 1.0], [5.5, 0.2], [2.0, 0.5], [8.0, 4.0]])
    d = _distance_to_polyline(q, poly, np.inf, np.full(len(q), 99.0), keep)
    # the nearest kept points: (4, 0) or (7, 0) at the gap's ends, the kept edges elsewhere
    np.testing.assert_allclose(d, [math.hypot(1.0, 1.0), math.hypot(1.5, 0.2), 0.5, 1.0], atol=1e-12)
    full = _distance_to_polyline(q, poly, np.inf, np.full(len(q), 99.0))
    np.testing.assert_allclose(full, [1.0, 0.2, 0.5, 1.0], atol=1e-12)
