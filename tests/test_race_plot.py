"""Race pictures: the per-step trace, ``mjrace race --plot``, the tournament's win-matrix heat map,
and the visual-only start/finish band and sky of the world model."""

from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from mjrace.cli import main
from mjrace.eval import tournament
from mjrace.eval.race_plot import (
    RacePlotStyle,
    figure_size,
    plot_race,
    race_figure,
    win_matrix_figure,
)
from mjrace.eval.race_runner import RaceSetup, run_race
from mjrace.eval.tournament import TournamentConfig, run_tournament
from mjrace.eval.trace import EVENT_KINDS, RaceTrace

SETUP = RaceSetup(track="oval", agents=("lqr", "pure-pursuit"), laps=1, seed=3)


@pytest.fixture(scope="module")
def traced():
    trace = RaceTrace()
    result = run_race(SETUP, progress=False, trace=trace)
    return trace, result


def test_trace_leaves_the_race_unchanged(traced):
    _, result = traced
    assert run_race(SETUP, progress=False) == result


def test_trace_holds_every_step_and_the_counted_collisions(traced):
    trace, result = traced
    n_steps = len(trace.time) - 1
    assert trace.xy.shape == (n_steps + 1, 2, 2) and trace.speed.shape == (n_steps + 1, 2)
    assert trace.time[0] == 0.0 and np.allclose(np.diff(trace.time), 0.02)
    assert trace.agents == list(SETUP.agents) and trace.result is result
    # The cars start on the grid, side by side at s = 0, and drive at racing speeds.
    assert np.linalg.norm(trace.xy[0, 0] - trace.xy[0, 1]) == pytest.approx(3.0, abs=0.1)
    assert 5.0 < trace.speed.max() < 40.0
    s, e = trace.track.to_frenet(trace.xy[trace.racing].reshape(-1, 2))
    assert np.all(np.abs(e) < 6.0)  # on the road while racing
    # Each car raced until it finished, and its lap ended within a step of the trace's time.
    for i, car in enumerate(result["cars"]):
        last = int(np.nonzero(trace.racing[:, i])[0][-1])
        assert trace.time[last] == pytest.approx(car["total_time_s"], abs=0.021)
        assert not trace.racing[last + 1:, i].any()
    for ev in trace.events:
        assert ev.kind in EVENT_KINDS and 0.0 < ev.time <= trace.time[-1]
    for i, car in enumerate(result["cars"]):
        kinds = [e.kind for e in trace.events_of(i)]
        assert kinds.count("wall") == car["wall_collisions"]
        assert kinds.count("rear_end") == car["opponent_collisions_from_behind"]
        assert kinds.count("rear_end") + kinds.count("contact") == car["opponent_collisions"]


def _fake_core(progress, xy, done=(False, False), walls=(0, 0), contacts=(0, 0), behind=(0, 0), t=0.0):
    recs = [SimpleNamespace(progress=p, s=p, laps_completed=0, done=d, wall_collisions=w,
                            opponent_collisions=c, opponent_collisions_from_behind=b)
            for p, d, w, c, b in zip(progress, done, walls, contacts, behind)]
    states = np.array([[x, y, 0.0, 10.0, 0.0, 0.0] for x, y in xy])
    world = SimpleNamespace(data=SimpleNamespace(xpos=np.zeros((2, 3))), car_body_ids=[0, 1],
                            last_actions=np.zeros((2, 2)))
    return SimpleNamespace(track="T", raceline=None, states=states, world=world,
                           race=SimpleNamespace(time=t, records=recs))


def test_overtakes_need_the_margin_and_collisions_are_rising_counters():
    trace = RaceTrace(overtake_margin_m=1.0)
    trace.start(_fake_core([0.0, 0.0], [(0, 0), (0, 3)]), ["a", "b"])
    steps = [
        dict(progress=[5.0, 3.0]),  # a leads by 2 m: the order is known, no overtake yet
        dict(progress=[6.0, 5.5]),  # inside the margin: nothing changes
        dict(progress=[7.0, 7.4]),  # b ahead, but by less than the margin
        dict(progress=[8.0, 9.5], walls=(1, 0)),  # b passes a; a hits a wall
        dict(progress=[9.0, 11.0], walls=(1, 0), contacts=(1, 1), behind=(1, 0)),
        dict(progress=[13.0, 12.0], walls=(1, 0), contacts=(1, 1), behind=(1, 0)),  # a back ahead
        dict(progress=[14.0, 15.5], walls=(1, 0), contacts=(1, 1), behind=(1, 0),
             done=(True, False)),  # a's race ends in this step: no overtake counted
        dict(progress=[14.0, 17.0], walls=(1, 0), contacts=(1, 1), behind=(1, 0),
             done=(True, False)),
    ]
    for k, st in enumerate(steps, start=1):
        core = _fake_core(xy=[(k, 0), (k, 3)], t=0.02 * k, **st)
        trace.record(core)
    trace.finish({"cars": []})
    got = [(e.kind, e.car, e.other, round(e.time, 2)) for e in trace.events]
    assert got == [
        ("wall", 0, None, 0.08),
        ("overtake", 1, 0, 0.08),
        ("rear_end", 0, None, 0.1),
        ("contact", 1, None, 0.1),
        ("overtake", 0, 1, 0.12),
    ]
    ov = trace.events_of(1, "overtake")[0]
    assert (ov.x, ov.y) == (4.0, 3.0)  # where the overtaking car was
    # a raced in the step it finished (the start and 7 steps), not in the step after
    assert trace.racing[:, 0].tolist() == [True] * 8 + [False]
    assert trace.racing[:, 1].all()


def test_race_figure_draws_each_path_coloured_by_speed_and_the_events(traced):
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    trace, result = traced
    fig = race_figure(trace)
    try:
        maps = fig.axes[:2]
        for i, ax in enumerate(maps):
            colls = [c for c in ax.collections if isinstance(c, LineCollection) and c.get_array() is not None]
            assert len(colls) == 1
            speeds = colls[0].get_array()
            assert len(speeds) == int(trace.racing[1:, i].sum())
            assert colls[0].norm.vmax == pytest.approx(trace.speed.max())
            assert result["cars"][i]["agent"] in ax.get_title()
        labels = [t.get_text() for t in fig.legends[0].get_texts()]
        n_walls = sum(c["wall_collisions"] for c in result["cars"])
        assert f"wall hit ({n_walls})" in labels and "racing line" in labels
        cbar_labels = [a.get_ylabel() for a in fig.axes]
        assert "speed (m/s)" in cbar_labels and "lap time (s)" in cbar_labels
        # The lap panel has one bar per car and lap, at the lap times.
        lap_ax = next(a for a in fig.axes if a.get_ylabel() == "lap time (s)")
        heights = sorted(round(p.get_height(), 6) for p in lap_ax.patches)
        assert heights == sorted(round(c["lap_times_s"][0], 6) for c in result["cars"])
    finally:
        plt.close(fig)


def test_cli_race_plot_writes_a_png_of_the_figure_size(tmp_path, capsys):
    png = tmp_path / "race.png"
    args = ["race", "--track", "oval", "--agents", "lqr,pure-pursuit", "--laps", "1", "--seed", "3",
            "--no-progress", "--plot", str(png)]
    assert main(args) == 0
    assert f"plot: {png}" in capsys.readouterr().out
    st = RacePlotStyle()
    w, h = figure_size(2, st)
    img = np.asarray(Image.open(png).convert("RGB"))
    assert img.shape[:2] == (round(h * st.dpi), round(w * st.dpi))
    # Not blank: many colours, and the speed colours (viridis greens/yellows) are on it.
    packed = (img[..., 0].astype(np.int32) << 16) | (img[..., 1].astype(np.int32) << 8) | img[..., 2]
    assert len(np.unique(packed)) > 500
    yellowish = (img[..., 0] > 180) & (img[..., 1] > 180) & (img[..., 2] < 90)
    assert yellowish.sum() > 200


@pytest.mark.parametrize("path, message", [("race.jpg", "must end in .png"),
                                           ("nowhere/race.png", "does not exist")])
def test_cli_race_plot_bad_path_exits_2_before_racing(path, message, tmp_path, capsys, monkeypatch):
    from mjrace.eval import race_runner

    monkeypatch.setattr(race_runner, "run_race", lambda *a, **k: pytest.fail("raced"))
    args = ["race", "--track", "oval", "--agents", "lqr,lqr", "--no-progress", "--plot",
            str(tmp_path / path)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_plot_race_refuses_an_empty_trace(tmp_path):
    from mjrace.errors import MjraceError

    with pytest.raises(MjraceError, match="empty"):
        plot_race(RaceTrace(), tmp_path / "x.png")


def _fake_race(setup, **kw):
    """Agent "a" always wins; "b" beats "c" only in even-seeded races."""
    a, b = setup.agents
    order = sorted((a, b), key=lambda x: {"a": 0, "b": 1 if setup.seed % 2 == 0 else 3, "c": 2}[x])
    cars = [{"agent": x, "position": order.index(x) + 1, "lap_times_s": [10.0],
             "mean_raceline_distance_m": 0.5, "wall_collisions": 0,
             "opponent_collisions_from_behind": 0, "illegal_lane_changes": 0} for x in (a, b)]
    return {"track": setup.track, "laps": setup.laps, "seed": setup.seed, "winner": order[0],
            "cars": cars}


def test_tournament_writes_the_win_matrix_heat_map(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    monkeypatch.setattr(tournament, "run_race", _fake_race)
    cfg = TournamentConfig(agents=("a", "b", "c"), tracks=("oval",), races_per_pair=4, laps=1)
    summary = run_tournament(cfg, tmp_path, progress=False)
    png = tmp_path / "win_matrix.png"
    assert png.is_file() and (tmp_path / "summary.md").is_file()
    assert not list(tmp_path.glob("*.tmp"))
    img = Image.open(png)
    assert img.format == "PNG" and min(img.size) > 300
    fig = win_matrix_figure(summary)
    try:
        share = fig.axes[0].images[0].get_array()
        # rows a, b, c against columns a, b, c: a won all; b beat c in 2 of 4 races
        assert share.mask.tolist() == [[True, False, False], [False, True, False], [False, False, True]]
        assert share[0, 1] == 1.0 and share[1, 0] == 0.0 and share[0, 2] == 1.0
        assert share[1, 2] == pytest.approx(0.5) and share[2, 1] == pytest.approx(0.5)
        texts = {t.get_text() for t in fig.axes[0].texts}
        assert {"4–0", "0–4", "2–2"} <= texts
    finally:
        plt.close(fig)


# ---------------------------------------------------------------- the world model: line and sky
@pytest.fixture(scope="module")
def world():
    from mjrace.sim.world import World
    from mjrace.tracks.registry import get_track

    w = World(get_track("oval"), cars=["h2h"])
    yield w
    w.close()


def test_start_finish_band_is_visual_only_and_invisible_to_lidar(world):
    import mujoco

    from mjrace.collision import GROUP_ROAD, ray_geomgroup

    m = world.model
    names = [m.geom(i).name for i in range(m.ngeom)]
    ids = [i for i, n in enumerate(names) if n == "start_line" or n.startswith("start_square_")]
    assert names.count("start_line") == 1 and len(ids) >= 8
    for g in ids:
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
        assert m.geom_group[g] == GROUP_ROAD and ray_geomgroup()[GROUP_ROAD] == 0
    # The band lies across the road at s = 0: as wide as the road, centred on the line.
    track = world.track
    line = names.index("start_line")
    s, _ = track.to_frenet(m.geom_pos[line][None, :2])
    assert min(float(s[0]), track.length - float(s[0])) < 0.05
    assert 2 * m.geom_size[line][1] == pytest.approx(track.width_left(0.0) + track.width_right(0.0))
    # A ray down onto the band hits it when every group counts, and never with the lidar's groups.
    origin = np.array([*m.geom_pos[line][:2], 2.0])
    down = np.array([0.0, 0.0, -1.0])
    geomid = np.zeros(1, dtype=np.int32)
    all_groups = np.ones(6, dtype=np.uint8)
    car = int(world.car_body_ids[0])  # the car stands on the line: look past it
    assert mujoco.mj_ray(m, world.data, origin, down, all_groups, 1, car, geomid) > 0
    assert int(geomid[0]) in ids
    assert mujoco.mj_ray(m, world.data, origin, down, ray_geomgroup(), 1, car, geomid) < 0
    assert int(geomid[0]) == -1


def test_world_has_a_skybox_and_renders_a_sky(world):
    import mujoco

    os.environ.setdefault("MUJOCO_GL", "egl")
    from mjrace.render.frames import chase_camera_frame, make_renderer

    m = world.model
    tex = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, "mjrace_sky")
    assert tex >= 0 and m.tex_type[tex] == mujoco.mjtTexture.mjTEXTURE_SKYBOX
    world.reset()
    r = make_renderer(m, 90, 160)
    try:
        img = chase_camera_frame(r, world, 0).astype(int)
    finally:
        r.close()
    top = img[:5].reshape(-1, 3).mean(axis=0)
    assert top[2] > 150 and top[2] > top[0]  # blue sky above the horizon, not black


def test_cli_race_trace_writes_every_step_of_every_car(tmp_path):
    """`mjrace race --trace t.csv`: one row per control step and car, in time order, with the
    state, the inputs held and the progress; the lap count reaches the race's laps."""
    import csv

    from mjrace.cli import main

    out = tmp_path / "trace.csv"
    assert main(["race", "--track", "oval", "--agents", "lqr,pure-pursuit", "--laps", "1",
                 "--trace", str(out), "--no-progress"]) == 0
    rows = list(csv.DictReader(out.open()))
    from mjrace.eval.trace import CSV_COLUMNS

    assert tuple(rows[0].keys()) == CSV_COLUMNS
    cars = [r for r in rows if r["car"] == "0"]
    assert len(cars) == len(rows) // 2 and cars[0]["agent"] == "lqr"
    t = [float(r["t"]) for r in cars]
    assert t[0] == 0.0 and all(b > a for a, b in zip(t, t[1:]))
    assert max(int(r["lap"]) for r in cars) == 1
    prog = [float(r["progress_m"]) for r in cars]
    assert prog[-1] > 100.0
    assert any(abs(float(r["steering"])) > 0.01 for r in cars) and float(cars[5]["throttle"]) > 0
    assert all(abs(float(r["z"])) < 1.0 for r in cars)  # flat track: on the road
    assert main(["race", "--track", "oval", "--trace", str(tmp_path / "t.txt")]) == 2
