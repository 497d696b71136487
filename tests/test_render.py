"""Offscreen frames (chase, TV, overhead cameras, HUD) and race videos, on EGL (Mesa on a CPU)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from mjrace.cli import main  # noqa: E402
from mjrace.render.frames import (  # noqa: E402
    CameraConfig,
    chase_camera_frame,
    draw_hud,
    make_renderer,
    overhead_frame,
    tv_camera_frame,
)

W, H = 160, 90
START = ((0.0, 1.5), (12.0, -1.5))  # (s, e) of each car


def _place(world, track, se) -> None:
    poses = []
    for s, e in se:
        p = track.to_cartesian(s, e)
        poses.append((p[0], p[1], float(track.heading(s)), 0.0))
    world.reset(poses=poses)


@pytest.fixture(scope="module")
def scene():
    from mjrace.sim.world import World
    from mjrace.tracks.registry import get_track

    track = get_track("oval")
    world = World(track, cars=["h2h", "h2h"], control_dt=0.02)
    _place(world, track, START)
    renderer = make_renderer(world.model, H, W)
    yield track, world, renderer
    renderer.close()
    world.close()


CAMERAS = {
    "chase": lambda r, w: chase_camera_frame(r, w, car=0),
    "tv": lambda r, w: tv_camera_frame(r, w, 0),
    "overhead": lambda r, w: overhead_frame(r, w),
}


@pytest.mark.parametrize("camera", sorted(CAMERAS))
def test_frame_has_requested_shape_and_shows_something(scene, camera):
    _, world, renderer = scene
    img = np.array(CAMERAS[camera](renderer, world))
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    # Not a blank or constant image: many colours and real contrast.
    assert img.std() > 10.0
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50


def test_cameras_differ_and_follow_their_car(scene):
    _, world, renderer = scene
    frames = {k: np.array(f(renderer, world)).astype(int) for k, f in CAMERAS.items()}
    for a in frames:
        for b in frames:
            if a < b:
                assert np.abs(frames[a] - frames[b]).mean() > 5.0, (a, b)
    # Each car's own chase / TV view.
    for fn in (lambda c: chase_camera_frame(renderer, world, car=c),
               lambda c: tv_camera_frame(renderer, world, c)):
        assert np.abs(np.array(fn(0)).astype(int) - np.array(fn(1)).astype(int)).mean() > 5.0
    # A TV camera further away sees a different picture of the same car.
    far = tv_camera_frame(renderer, world, 0, CameraConfig(tv_distance_m=30.0, tv_elevation_deg=-60))
    assert np.abs(np.array(far).astype(int) - frames["tv"]).mean() > 5.0


def test_overhead_frame_uses_the_track_camera(scene):
    _, world, renderer = scene
    img = np.array(overhead_frame(renderer, world))
    renderer.update_scene(world.data, camera="overhead")
    np.testing.assert_array_equal(img, renderer.render())
    renderer.update_scene(world.data, camera=-1)  # MuJoCo's free camera
    assert np.abs(img.astype(int) - renderer.render().astype(int)).mean() > 5.0


def test_chase_frame_changes_when_the_car_moves(scene):
    track, world, renderer = scene
    before = np.array(chase_camera_frame(renderer, world, car=0)).astype(int)
    _place(world, track, ((60.0, 0.0), START[1]))
    try:
        after = np.array(chase_camera_frame(renderer, world, car=0)).astype(int)
        assert np.abs(after - before).mean() > 5.0
    finally:
        _place(world, track, START)  # back to the start for the other tests


def test_draw_hud_draws_text_box_in_a_corner():
    rng = np.random.default_rng(0)
    frame = rng.integers(100, 200, size=(H * 2, W * 2, 3), dtype=np.uint8)
    orig = frame.copy()
    out = draw_hud(frame, ["t 1.00 s", "P1 lqr"])
    np.testing.assert_array_equal(frame, orig)  # a new array
    assert out.shape == frame.shape and out.dtype == np.uint8
    corner = out[10:30, 10:40].astype(int)
    assert (corner != orig[10:30, 10:40]).mean() > 0.9  # the box darkens the top left
    assert corner.max() > 230  # ... with white text on it
    np.testing.assert_array_equal(out[-40:, -40:], orig[-40:, -40:])  # the rest untouched
    right = draw_hud(frame, ["x"], corner="top-right")
    np.testing.assert_array_equal(right[:, :40], orig[:, :40])
    assert (right[12:30, -24:-10] != orig[12:30, -24:-10]).mean() > 0.9


def test_cli_race_video_has_size_and_frames_of_the_race(tmp_path, capsys):
    import imageio.v2 as imageio

    video, res = tmp_path / "race.mp4", tmp_path / "race.json"
    fps = 10
    rc = main(["race", "--track", "oval", "--agents", "lqr", "--laps", "1", "--no-progress",
               "--video", str(video), "--size", f"{W}x{H}", "--fps", str(fps), "--json", str(res)])
    assert rc == 0, capsys.readouterr().err
    assert f"video: {video}" in capsys.readouterr().out
    duration = json.loads(res.read_text())["cars"][0]["total_time_s"]
    assert duration > 5.0
    reader = imageio.get_reader(str(video))
    try:
        assert reader.get_meta_data()["fps"] == pytest.approx(fps)
        frames = [np.asarray(f) for f in reader]
    finally:
        reader.close()
    assert frames[0].shape == (H, W, 3)
    # One frame every 1/fps s of race time.
    assert abs(len(frames) - fps * duration) <= 2, (len(frames), duration)
    # The car moves: the TV camera's picture changes over the race.
    assert np.abs(frames[0].astype(int) - frames[len(frames) // 2].astype(int)).mean() > 3.0


def test_short_race_video_from_run_race(tmp_path):
    import imageio.v2 as imageio

    from mjrace.eval.race_runner import RaceSetup, VideoConfig, run_race

    video = tmp_path / "short.mp4"
    setup = RaceSetup(track="oval", agents=("pure-pursuit",), laps=1, time_limit_factor=0.0,
                      time_limit_extra_s=0.4)
    run_race(setup, video=video, video_config=VideoConfig(width=W, height=H, fps=25,
                                                          camera="overhead"), progress=False)
    reader = imageio.get_reader(str(video))
    try:
        frames = [np.asarray(f) for f in reader]
    finally:
        reader.close()
    assert frames[0].shape == (H, W, 3)
    assert abs(len(frames) - 0.4 * 25) <= 2


@pytest.mark.parametrize("camera", sorted(CAMERAS))
def test_frames_show_the_current_wheel_spin(scene, camera):
    """The step loop only integrates the wheel angles; every frame function writes them."""
    track, world, renderer = scene
    _place(world, track, START)
    CAMERAS[camera](renderer, world)
    q0 = world.model.geom_quat[world.wheel_geom_ids].copy()
    for _ in range(3):
        world.step([[1.0, 0.5], [0.0, 0.0]])
    CAMERAS[camera](renderer, world)
    q1 = world.model.geom_quat[world.wheel_geom_ids]
    assert not np.allclose(q0[0], q1[0]) and np.allclose(q0[1], q1[1])
    _place(world, track, START)
