"""Drive a race yourself: MuJoCo's interactive viewer with a keyboard-driven car (``mjrace view``).

:func:`run_viewer` builds the race like :func:`mjrace.eval.race_runner.run_race` (the agent
name ``human`` becomes a :class:`~mjrace.control.human.HumanAgent`, every other name is an
agent of the registry), opens ``mujoco.viewer.launch_passive`` on the race's model, and steps
the race in real time (``ViewerConfig.realtime``): agents act, the world steps, the viewer
syncs. The viewer's ``key_callback`` feeds the human's :class:`~mjrace.control.human.KeyboardState`
(arrow keys; see that module for how presses become throttle and steering). Lap times,
standings and the driver's input are drawn with the viewer's ``set_texts`` overlay. The camera
starts as car 0's chase camera; the viewer's own keys (``Esc``: free camera, ``[`` / ``]``:
next camera) still work.

The viewer needs a desktop: without ``DISPLAY`` and ``WAYLAND_DISPLAY`` it raises
:class:`NoDisplayError` (``mjrace view`` exits with status 2 and points to ``mjrace race
--video``). It opens its window through GLFW (GLX on X11), whatever ``MUJOCO_GL`` says.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mjrace.agents import make_agent
from mjrace.control.human import HumanAgent, KeyboardConfig, KeyboardState
from mjrace.errors import MjraceError
from mjrace.eval.race_runner import RaceSetup, agent_actions, lap_estimate, prepare_race

#: The agent name that stands for the person at the keyboard.
HUMAN = "human"

NO_DISPLAY_MESSAGE = (
    "mjrace view needs a desktop (neither DISPLAY nor WAYLAND_DISPLAY is set); without one, "
    "record the race as a video instead: mjrace race --video race.mp4"
)


class NoDisplayError(MjraceError):
    """The viewer cannot open a window: no display, or the display refuses a GL window."""


@dataclass(frozen=True)
class ViewerConfig:
    """How the viewer runs the race.

    Attributes:
        realtime: race seconds per wall-clock second (1: real time; the race runs slower when
            the agents and physics cannot keep up).
        max_time_s: close the viewer after this much race time (``None``: when the window is
            closed; the window stays open on the results after the race ends).
        frame_rate_hz: most viewer syncs (frames) per wall-clock second.
        show_ui: show MuJoCo's side panels.
        keyboard: how key presses become the human's throttle and steering.
        human_stuck_time_s: in a race with a human, a car counts as stuck after standing this
            long (the race rules' ``stuck_time_s``, 3 s for the agents): a person needs longer
            to get going, or to back out of a wall.
    """

    realtime: float = 1.0
    max_time_s: float | None = None
    frame_rate_hz: float = 60.0
    show_ui: bool = False
    keyboard: KeyboardConfig = field(default_factory=KeyboardConfig)
    human_stuck_time_s: float = 20.0

    def __post_init__(self) -> None:
        if not self.realtime > 0:
            raise MjraceError(f"ViewerConfig.realtime must be positive, got {self.realtime}")
        if self.max_time_s is not None and not self.max_time_s > 0:
            raise MjraceError(f"ViewerConfig.max_time_s must be positive, got {self.max_time_s}")
        if not self.human_stuck_time_s > 0:
            raise MjraceError(f"ViewerConfig.human_stuck_time_s must be positive, got {self.human_stuck_time_s}")
        if not self.frame_rate_hz > 0:
            raise MjraceError(f"ViewerConfig.frame_rate_hz must be positive, got {self.frame_rate_hz}")


def has_display(environ: dict[str, str] | os._Environ | None = None) -> bool:
    """True when a desktop is there to open a window on (``DISPLAY`` or ``WAYLAND_DISPLAY``)."""
    env = os.environ if environ is None else environ
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def check_display() -> None:
    """Raise :class:`NoDisplayError` unless a GLFW window can be opened.

    ``mujoco.viewer.launch_passive`` starts GLFW in its own thread and waits for it without a
    time limit, so a display that refuses GLFW would hang it; GLFW is tried here first.
    """
    if not has_display():
        raise NoDisplayError(NO_DISPLAY_MESSAGE)
    import warnings

    import glfw

    with warnings.catch_warnings(record=True) as caught:  # pyglfw reports its errors as warnings
        warnings.simplefilter("always")
        ok = glfw.init()
    if not ok:
        display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        why = "; ".join(_glfw_message(w.message) for w in caught) or "GLFW failed to start"
        raise NoDisplayError(f"cannot open a window on display {display!r} ({why}); without a "
                             "desktop, record the race instead: mjrace race --video race.mp4")


def _glfw_message(warning) -> str:
    """GLFW's own words from a ``glfw.GLFWError`` ("(65550) b'X11: ...'" -> "X11: ...")."""
    text = str(warning)
    head, sep, rest = text.partition(" b'")
    return rest[:-1] if sep and rest.endswith("'") else text


def make_agents(names: tuple[str, ...], keyboard: KeyboardState) -> list:
    """The agents of a viewer race: ``human`` drives with ``keyboard``, others by name."""
    if sum(n == HUMAN for n in names) > 1:
        raise MjraceError("only one car can be driven by 'human' (one keyboard)")
    return [HumanAgent(keyboard) if n == HUMAN else make_agent(n) for n in names]


def overlay_texts(core, names: list[str], keyboard: KeyboardState | None, human: int | None,
                  message: str = "") -> list[tuple[int, int, str, str]]:
    """The viewer's text overlay: the driver's lap times and input (top left), the standings
    (top right), the keys (bottom left); as ``(font, gridpos, left column, right column)``."""
    import mujoco

    recs = core.race.records
    laps = core.race.config.laps
    states = core.world.car_states()
    me = 0 if human is None else human
    r = recs[me]
    speed = float(np.hypot(states[me, 3], states[me, 4]))
    lap_now = core.race.time - r.lap_start_time if not r.done else float("nan")

    def fmt(t: float | None) -> str:
        return "-" if t is None or not np.isfinite(t) else f"{t:6.2f} s"

    best = min(r.lap_times) if r.lap_times else None
    last = r.lap_times[-1] if r.lap_times else None
    left = ["race time", "lap", "this lap", "last lap", "best lap", "racing line", "speed"]
    right = [fmt(core.race.time), f"{min(r.laps_completed + 1, laps)}/{laps}", fmt(lap_now),
             fmt(last), fmt(best), fmt(lap_estimate(core)), f"{speed:5.1f} m/s"]
    if keyboard is not None:
        left.append("throttle / steer")
        right.append(f"{keyboard.throttle:+.2f} / {keyboard.steer:+.2f}")
    order = sorted(range(len(recs)), key=lambda i: (recs[i].position or 99, -recs[i].progress))
    lead = recs[order[0]].progress
    st_left, st_right = [], []
    for rank, i in enumerate(order, start=1):
        who = "you" if i == human else names[i]
        rec = recs[i]
        st_left.append(f"P{rank} {who}")
        if rec.finish_time is not None:
            st_right.append(f"finished {rec.finish_time:6.2f} s")
        elif rec.done:
            st_right.append(str(rec.end_reason))
        else:
            gap = "leader" if rank == 1 else f"-{lead - rec.progress:5.1f} m"
            st_right.append(f"lap {min(rec.laps_completed + 1, laps)}/{laps}  {gap}")
    font = mujoco.mjtFontScale.mjFONTSCALE_150
    texts = [
        (font, mujoco.mjtGridPos.mjGRID_TOPLEFT, "\n".join(left), "\n".join(right)),
        (font, mujoco.mjtGridPos.mjGRID_TOPRIGHT, "\n".join(st_left), "\n".join(st_right)),
    ]
    if keyboard is not None:
        help_left = "Up\nDown\nLeft / Right\nclose window"
        help_right = "more throttle (latched)\ncut throttle, then brake\nsteer (tap, or hold)\nquit"
        texts.append((font, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT, help_left, help_right))
    if message:
        texts.append((mujoco.mjtFontScale.mjFONTSCALE_200, mujoco.mjtGridPos.mjGRID_TOP, message, ""))
    return texts


def _result(core, setup: RaceSetup) -> dict[str, Any]:
    core.race.finalize_positions()
    winner = core.race.winner
    cars = [{"agent": setup.agents[i], **rec.summary(), "illegal_lane_changes": None}
            for i, rec in enumerate(core.race.records)]
    return {"track": setup.track, "car": setup.car, "laps": setup.laps, "seed": setup.seed,
            "raceline_lap_time_s": lap_estimate(core),
            "winner": None if winner is None else setup.agents[winner], "winner_index": winner,
            "cars": cars}


def with_human_rules(setup: RaceSetup, cfg: ViewerConfig) -> RaceSetup:
    """``setup`` with the stuck time of :attr:`ViewerConfig.human_stuck_time_s` (unless the
    setup's own ``env_overrides`` set it)."""
    race = setup.env_overrides.get("race", {})
    if dataclasses.is_dataclass(race):
        return setup  # a full RaceConfig given: its rules stand
    race = {"stuck_time_s": cfg.human_stuck_time_s, **race}
    return dataclasses.replace(setup, env_overrides={**setup.env_overrides, "race": race})


def _set_chase_camera(handle, core, car: int) -> None:
    import mujoco

    name = core.world.camera_names[car]["chase"] if hasattr(core.world, "camera_names") else f"car{car}_chase"
    cam_id = mujoco.mj_name2id(core.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cam_id < 0:
        return
    with handle.lock():
        handle.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        handle.cam.fixedcamid = cam_id


def _join_viewer_thread(timeout_s: float = 5.0) -> None:
    """Wait for the viewer's thread to tear its window down: exiting the interpreter while it
    still runs crashes GLFW's clean-up (a segmentation fault at exit)."""
    for t in threading.enumerate():
        if "_launch_internal" in t.name and t is not threading.current_thread():
            t.join(timeout_s)


def run_viewer(setup: RaceSetup, config: ViewerConfig | None = None) -> dict[str, Any]:
    """Open the viewer on the race ``setup`` and run it until the window closes (or
    ``config.max_time_s``); returns the results (as :func:`run_race`'s, without lane changes,
    and ``viewer``: the race time run and the wall-clock time it took)."""
    cfg = config or ViewerConfig()
    check_display()
    keyboard = KeyboardState(cfg.keyboard)
    agents = make_agents(tuple(setup.agents), keyboard)
    human = next((i for i, n in enumerate(setup.agents) if n == HUMAN), None)
    if human is not None:
        setup = with_human_rules(setup, cfg)
    core, agents = prepare_race(setup, agents)
    import mujoco.viewer

    names = list(setup.agents)
    handle = mujoco.viewer.launch_passive(
        core.model, core.data, key_callback=keyboard.key_callback,
        show_left_ui=cfg.show_ui, show_right_ui=cfg.show_ui,
    )
    actions = np.zeros((core.n_cars, 2))
    frame_dt = 1.0 / cfg.frame_rate_hz
    start = time.perf_counter()
    try:
        _set_chase_camera(handle, core, 0 if human is None else human)
        last_frame = -np.inf
        while handle.is_running():
            t_race = core.race.time
            if cfg.max_time_s is not None and t_race >= cfg.max_time_s - 1e-9:
                break
            running = not core.race.finished
            if running:
                agent_actions(core, agents, actions)
                core.step(actions)
            now = time.perf_counter()
            if now - last_frame >= frame_dt or not running:
                last_frame = now
                message = "" if running else f"race over: winner {names[core.race.winner] if core.race.winner is not None else 'none'}"
                core.world.sync_visuals()
                handle.set_texts(overlay_texts(core, names, keyboard if human is not None else None,
                                               human, message))
                handle.sync()
            if not running:
                if cfg.max_time_s is not None:
                    break
                time.sleep(frame_dt)
                continue
            wait = start + core.race.time / cfg.realtime - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
    finally:
        wall = time.perf_counter() - start
        handle.close()
        _join_viewer_thread()
    result = _result(core, setup)
    result["viewer"] = {"race_time_s": core.race.time, "wall_time_s": wall}
    core.close()
    return result
