"""Render the pictures of docs/tracks.md's 3D section: a bridged figure eight (the car under the
bridge, then on it) and a banked, elevated generated track, offscreen (``MUJOCO_GL=egl``).

    MUJOCO_GL=egl python scripts/render_3d_figures.py --out docs/figures

The figure eight is the lemniscate of the crossing tests (radius 80 m, 8 m wide), imported from
TUM CSV with its bridge; the generated track is ``generate_track(202, "ccw", "steep")`` with
2 m of elevation and up to 6 degrees of banking. The car is the ``formula`` car on the figure eight and ``h2h`` on
the generated track, placed on the road by the World (no race is run).

``--suzuka FILE`` also renders Suzuka's crossover (``track3d_suzuka.png``) from a TUM CSV of the
circuit (not shipped: the TUM racetrack database's ``Suzuka.csv``), imported with its bridge, a
``formula`` car on each branch before the crossing.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from mjrace.render.frames import CameraConfig, make_renderer, tv_camera_frame
from mjrace.sim.world import World
from mjrace.tracks.generator import GeneratorConfig, generate_track
from mjrace.tracks.io import read_tum

SIZE = (480, 800)  # height, width


def figure_eight_csv(path: Path, radius: float = 80.0, n: int = 400) -> Path:
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    x, y = radius * np.sin(t), radius * np.sin(t) * np.cos(t)
    path.write_text("# x_m,y_m,w_tr_right_m,w_tr_left_m\n"
                    + "\n".join(f"{a:.6f},{b:.6f},4.0,4.0" for a, b in zip(x, y)) + "\n")
    return path


def _write(renderer, data, camera, out: Path) -> None:
    import imageio.v3 as iio

    renderer.update_scene(data, camera=camera)
    iio.imwrite(out, renderer.render())
    print(f"wrote {out}")


def crossing_view(world: World, s_cars: list[float], out: Path, lookat=(0.0, 0.0, 2.0),
                  distance: float = 38.0, azimuth: float = 0.0) -> None:
    """The cars at ``s_cars`` (on the centerline), seen from a free camera above the crossing
    at ``lookat``, between the two branches."""
    import mujoco

    tr = world.track
    poses = [(*tr.to_cartesian(s, 0.0), float(tr.heading(s)), 0.0) for s in s_cars]
    world.reset(poses=poses)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, -24.0
    renderer = make_renderer(world.model, *SIZE)
    world.sync_visuals()
    _write(renderer, world.data, cam, out)
    renderer.close()


def chase_view(world: World, s: float, camera: CameraConfig, out: Path) -> None:
    tr = world.track
    xy = tr.to_cartesian(s, 0.0)
    world.reset(poses=[(float(xy[0]), float(xy[1]), float(tr.heading(s)), 0.0)])
    renderer = make_renderer(world.model, *SIZE)
    import imageio.v3 as iio

    iio.imwrite(out, tv_camera_frame(renderer, world, 0, camera))
    print(f"wrote {out}")
    renderer.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures", help="folder for the PNG files")
    ap.add_argument("--suzuka", type=Path, default=None, help="TUM CSV of Suzuka: also render its bridge")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        f8 = read_tum(figure_eight_csv(Path(tmp) / "figure_eight.csv"))
    world = World(f8, cars=["formula", "formula"])
    # car 0 on the lower branch 12 m before the crossing, car 1 on the deck 12 m before it
    crossing_view(world, [f8.length - 12.0, 0.5 * f8.length - 12.0], out / "track3d_bridge.png")
    world.close()
    banked = generate_track(202, "ccw", "steep", GeneratorConfig(elevation_amplitude_m=2.0,
                                                               bank_max_rad=np.radians(6.0)))
    world = World(banked, cars=["h2h"])
    s_turn = float(banked.sample(1.0)[np.argmax(np.abs(banked.banking(banked.sample(1.0))))]) - 8.0
    chase_view(world, s_turn, CameraConfig(tv_distance_m=14.0, tv_elevation_deg=-18.0,
                                          tv_azimuth_offset_deg=150.0), out / "track3d_banked.png")
    world.close()
    if args.suzuka is not None:
        suzuka_view(args.suzuka, out / "track3d_suzuka.png")


def suzuka_view(csv: Path, out: Path) -> None:
    """Suzuka's crossover: the imported bridge, a car on each branch 30 m before the crossing."""
    from mjrace.tracks.crossings import find_crossings

    track = read_tum(csv)
    (cross,) = find_crossings(track)
    lower, upper = sorted((cross.s_a, cross.s_b), key=lambda s: float(track.elevation(s)))
    x, y = track.to_cartesian(lower, 0.0)
    world = World(track, cars=["formula", "formula"])
    # look along the lower road from behind its car, the deck crossing the view
    azimuth = float(np.degrees(track.heading(lower))) + 200.0
    crossing_view(world, [lower - 30.0, upper - 30.0], out, lookat=(float(x), float(y), 2.5),
                  distance=70.0, azimuth=azimuth)
    world.close()


if __name__ == "__main__":
    main()
