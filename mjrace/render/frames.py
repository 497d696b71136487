"""Offscreen frames of a race: chase, TV-style and overhead cameras, with a HUD.

Rendering needs an OpenGL backend, which MuJoCo chooses from ``MUJOCO_GL`` when it is first
imported: ``import mjrace`` sets ``MUJOCO_GL=egl`` when it is unset and there is no display (EGL
works on a GPU and, through Mesa's llvmpipe, on a CPU-only machine). If no context can be made
anyway (mujoco imported before mjrace, EGL libraries missing), :func:`make_renderer` raises a
:class:`~mjrace.errors.RenderError` that says which variable to set. Shadows and reflections are
off: they are the main cost of software rendering.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass

import numpy as np

from mjrace.errors import RenderError


def ensure_gl_backend() -> str:
    """Set ``MUJOCO_GL=egl`` if no backend is chosen; returns the backend in use (effective only
    before mujoco is first imported, which ``import mjrace`` arranges)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
    return os.environ["MUJOCO_GL"]


#: What to do when no OpenGL context can be made.
GL_HELP = ("set MUJOCO_GL=egl (GPU, or Mesa on the CPU: apt install libegl1 libegl-mesa0) or "
           "MUJOCO_GL=osmesa before starting Python (with a display, MUJOCO_GL=glfw)")


@dataclass(frozen=True)
class CameraConfig:
    """The TV-style camera, which follows the leading car from behind and above.

    Attributes:
        mode: ``"chase"`` (the car's own chase camera), ``"tv"`` (tracking camera following the
            leader) or ``"overhead"`` (the track's top-down camera).
        tv_distance_m: distance of the TV camera from the tracked car, in car lengths.
        tv_elevation_deg: elevation of the TV camera (negative looks down).
        tv_azimuth_offset_deg: azimuth relative to the car's heading (180: from behind).
    """

    mode: str = "tv"
    tv_distance_m: float = 9.0
    tv_elevation_deg: float = -22.0
    tv_azimuth_offset_deg: float = 180.0


def make_renderer(model, height: int, width: int):
    """A ``mujoco.Renderer`` with shadows and reflections off."""
    ensure_gl_backend()
    import mujoco

    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    try:
        with warnings.catch_warnings():  # GLFW warns before failing; the error below says it all
            warnings.simplefilter("ignore")
            renderer = mujoco.Renderer(model, height=height, width=width)
    except (mujoco.FatalError, RuntimeError, ImportError, AttributeError) as exc:
        backend = os.environ.get("MUJOCO_GL", "<unset>")
        raise RenderError(f"cannot render: no OpenGL context with MUJOCO_GL={backend} ({exc}); {GL_HELP}") from None
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
    return renderer


def _sync(world) -> None:
    """Bring the world's visual-only state (wheel spin and steering) up to date."""
    sync = getattr(world, "sync_visuals", None)
    if sync is not None:
        sync()


def _car_camera_name(world, car: int, kind: str) -> str:
    return world.camera_names[car][kind] if hasattr(world, "camera_names") else f"car{car}_{kind}"


def chase_camera_frame(renderer, world, car: int = 0) -> np.ndarray:
    """An RGB frame ``(H, W, 3)`` from car ``car``'s chase camera."""
    _sync(world)
    renderer.update_scene(world.data, camera=_car_camera_name(world, car, "chase"))
    return renderer.render()


def tv_camera_frame(renderer, world, car: int, config: CameraConfig | None = None) -> np.ndarray:
    """An RGB frame from a tracking camera behind and above car ``car``."""
    import mujoco

    cfg = config or CameraConfig()
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = int(world.car_body_ids[car])
    length = float(getattr(world.cars[car], "length", 0.6))
    cam.distance = cfg.tv_distance_m * length
    cam.elevation = cfg.tv_elevation_deg
    yaw = float(world.car_states()[car, 2])
    cam.azimuth = np.rad2deg(yaw) + cfg.tv_azimuth_offset_deg
    _sync(world)
    renderer.update_scene(world.data, camera=cam)
    return renderer.render()


def overhead_frame(renderer, world) -> np.ndarray:
    """An RGB frame from the track's overhead camera (or the free camera without a track)."""
    import mujoco

    name = getattr(world, "overhead_camera", None) or "overhead"
    if mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
        name = None  # no track (no overhead camera): the free camera
    _sync(world)
    renderer.update_scene(world.data, camera=name if name else -1)
    return renderer.render()


def draw_hud(frame: np.ndarray, lines: list[str], corner: str = "top-left") -> np.ndarray:
    """Text lines drawn on a dark box in a corner of ``frame`` (returns a new array)."""
    from PIL import Image, ImageDraw, ImageFont

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    font = ImageFont.load_default()
    pad, line_h = 6, 14
    width = max((draw.textlength(t, font=font) for t in lines), default=0) + 2 * pad
    height = line_h * len(lines) + 2 * pad
    x0 = 8 if corner.endswith("left") else frame.shape[1] - width - 8
    y0 = 8
    draw.rectangle([x0, y0, x0 + width, y0 + height], fill=(0, 0, 0, 150))
    for k, text in enumerate(lines):
        draw.text((x0 + pad, y0 + pad + k * line_h), text, fill=(255, 255, 255, 255), font=font)
    return np.asarray(img)
