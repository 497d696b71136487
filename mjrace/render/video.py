"""Race videos: frames at a fixed rate of race time, a HUD, written to mp4 as they come."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mjrace.render.frames import (
    CameraConfig,
    chase_camera_frame,
    draw_hud,
    ensure_gl_backend,
    make_renderer,
    overhead_frame,
    tv_camera_frame,
)


class RaceRecorder:
    """Captures frames of a running :class:`~mjrace.task.core.RaceCore` into an mp4 file.

    Args:
        core: the race being run.
        path: the ``.mp4`` file to write.
        config: a :class:`~mjrace.eval.race_runner.VideoConfig` (size, fps, camera).
        names: agent names shown in the HUD.
    """

    def __init__(self, core, path: Path, config, names: list[str]) -> None:
        ensure_gl_backend()
        import imageio.v2 as imageio

        self.core = core
        self.config = config
        self.names = names
        self.renderer = make_renderer(core.model, config.height, config.width)
        self.camera = CameraConfig(mode=config.camera)
        self.writer = imageio.get_writer(str(path), fps=config.fps, codec="libx264", quality=7,
                                         macro_block_size=2)  # H.264 (yuv420p) needs even sizes
        self.period = 1.0 / config.fps
        self.next_time = 0.0
        self.frames = 0
        self.path = path

    def maybe_capture(self) -> None:
        """Write a frame if the race clock has reached the next frame time."""
        if self.core.race.time + 1e-9 < self.next_time:
            return
        self.next_time += self.period
        self.writer.append_data(self.frame())
        self.frames += 1

    def _leader(self) -> int:
        recs = self.core.race.records
        return int(np.argmax([r.progress for r in recs]))

    def frame(self) -> np.ndarray:
        core = self.core
        world = core.world
        mode = self.camera.mode
        if mode == "chase":
            img = chase_camera_frame(self.renderer, world, car=0)
        elif mode == "overhead":
            img = overhead_frame(self.renderer, world)
        else:
            img = tv_camera_frame(self.renderer, world, self._leader(), self.camera)
        return draw_hud(img, self.hud_lines())

    def hud_lines(self) -> list[str]:
        core = self.core
        recs = core.race.records
        states = core.world.car_states()
        order = np.argsort([-r.progress for r in recs])
        lead_prog = recs[order[0]].progress
        laps = core.race.config.laps
        lines = [f"t {core.race.time:6.2f} s"]
        for rank, i in enumerate(order, start=1):
            r = recs[i]
            lap = min(r.laps_completed + 1, laps)
            speed = float(np.hypot(states[i, 3], states[i, 4]))
            gap_m = lead_prog - r.progress
            gap_s = gap_m / max(speed, 1.0)
            gap = "leader" if rank == 1 else f"+{gap_s:4.2f} s"
            lines.append(f"P{rank} {self.names[i][:12]:12s} lap {lap}/{laps} {speed:5.1f} m/s {gap}")
        return lines

    def close(self) -> None:
        if self.frames == 0:
            self.writer.append_data(self.frame())
            self.frames += 1
        self.writer.close()
        self.renderer.close()
