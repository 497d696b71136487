"""``mjrace view``: the keyboard driver, the on-screen texts, and the no-display exit; one slow
run of the real viewer window under Xvfb."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from mjrace.cli import main
from mjrace.control.agent import AgentContext, AgentObservation
from mjrace.control.human import (
    KEY_DOWN,
    KEY_LEFT,
    KEY_RIGHT,
    KEY_UP,
    HumanAgent,
    KeyboardConfig,
    KeyboardState,
)
from mjrace.errors import ConfigError, MjraceError
from mjrace.eval import viewer
from mjrace.eval.race_runner import RaceSetup


def _press(kb: KeyboardState, *keys: int) -> None:
    for k in keys:
        kb.key_callback(k)


def test_throttle_is_latched_in_steps_and_down_cuts_then_brakes():
    kb = KeyboardState(KeyboardConfig(throttle_step=0.25))
    _press(kb, KEY_UP)
    assert kb.action(0.02)[0] == 0.25
    assert kb.action(1.0)[0] == 0.25  # latched: no decay
    _press(kb, KEY_UP, KEY_UP, KEY_UP, KEY_UP, KEY_UP)
    assert kb.action(0.02)[0] == 1.0  # capped at full throttle
    _press(kb, KEY_DOWN)
    assert kb.action(0.02)[0] == 0.0  # one press cuts the throttle
    _press(kb, KEY_DOWN, KEY_DOWN)
    assert kb.action(0.02)[0] == -0.5  # further presses brake
    _press(kb, *[KEY_DOWN] * 6)
    assert kb.action(0.02)[0] == -1.0
    _press(kb, KEY_UP)
    assert kb.action(0.02)[0] == 0.0  # Up releases the brake first
    assert kb.presses == 1 + 5 + 1 + 2 + 6 + 1


def test_steering_adds_per_press_turns_at_once_and_returns_to_straight():
    cfg = KeyboardConfig(steer_step=0.3, steer_return_s=0.5)
    kb = KeyboardState(cfg)
    _press(kb, KEY_LEFT, KEY_LEFT)
    a = kb.action(0.02)
    assert a[1] == pytest.approx(0.6) and a[1] > 0  # left is positive steering
    # decays with the time constant: after 0.5 s about 1/e of it is left
    for _ in range(25):
        kb.action(0.02)
    assert kb.action(0.02)[1] == pytest.approx(0.6 * math.exp(-26 * 0.02 / 0.5), rel=1e-6)
    _press(kb, KEY_RIGHT)
    assert kb.action(0.02)[1] == pytest.approx(-0.3)  # the other way at once, not via zero
    _press(kb, *[KEY_RIGHT] * 5)
    assert kb.action(0.02)[1] == -1.0
    for _ in range(500):
        kb.action(0.02)
    assert kb.action(0.02)[1] == 0.0  # back to exactly straight
    _press(kb, ord("A"), 32)  # other keys do nothing
    assert kb.action(0.02).tolist() == [0.0, 0.0]


def test_human_agent_acts_on_the_keyboard_at_the_control_period():
    kb = KeyboardState(KeyboardConfig(steer_step=0.5, steer_return_s=0.1))
    agent = HumanAgent(kb)
    agent.reset(AgentContext(track=None, car=None, control_dt=0.05))
    _press(kb, KEY_UP, KEY_UP, KEY_LEFT)
    ob = AgentObservation(states=np.zeros((2, 6)))
    assert agent.act(ob).tolist() == [0.5, 0.5]
    assert agent.act(ob)[1] == pytest.approx(0.5 * math.exp(-0.5))
    agent.reset(AgentContext(track=None, car=None))
    assert agent.act(ob).tolist() == [0.0, 0.0]


@pytest.mark.parametrize("kw", [{"throttle_step": 0.0}, {"steer_step": 1.5},
                                {"steer_return_s": float("nan")}])
def test_keyboard_config_rejects_bad_values(kw):
    with pytest.raises(ConfigError):
        KeyboardConfig(**kw)


def test_has_display_reads_display_and_wayland():
    assert not viewer.has_display({})
    assert not viewer.has_display({"DISPLAY": ""})
    assert viewer.has_display({"DISPLAY": ":0"})
    assert viewer.has_display({"WAYLAND_DISPLAY": "wayland-0"})


def test_view_without_a_display_exits_2_and_points_to_the_video(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    run_viewer = viewer.run_viewer
    monkeypatch.setattr(viewer, "run_viewer", lambda *a, **k: pytest.fail("viewer started"))
    assert main(["view", "--agents", "human,lqr", "--track", "oval"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("mjrace: error: mjrace view needs a desktop")
    assert "mjrace race" in err and "--video" in err
    with pytest.raises(viewer.NoDisplayError):
        run_viewer(RaceSetup(track="oval", agents=("human", "lqr")))


def test_view_with_a_display_that_refuses_glfw_exits_2(monkeypatch, capsys):
    monkeypatch.setenv("DISPLAY", ":987654")  # no X server there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", "--agents", "human,lqr"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "cannot open a window on display ':987654'" in err and "Failed to open display" in err
    assert "--video" in err


def test_one_human_only_and_other_names_come_from_the_registry():
    kb = KeyboardState()
    agents = viewer.make_agents(("human", "lqr"), kb)
    assert isinstance(agents[0], HumanAgent) and agents[0].keyboard is kb
    assert agents[1].name == "lqr"
    with pytest.raises(MjraceError, match="only one car"):
        viewer.make_agents(("human", "human"), kb)


def test_viewer_race_drives_the_human_car_and_shows_lap_texts():
    from mjrace.eval.race_runner import agent_actions, prepare_race

    kb = KeyboardState()
    setup = RaceSetup(track="oval", agents=("human", "lqr"), laps=2, seed=0,
                      env_overrides={"race": {"grid_offset_m": 1.4}})
    setup = viewer.with_human_rules(setup, viewer.ViewerConfig(human_stuck_time_s=15.0))
    core, agents = prepare_race(setup, viewer.make_agents(setup.agents, kb))
    try:
        # a person gets longer to get going than the agents' 3 s; other overrides stay
        assert core.race.config.stuck_time_s == 15.0 and core.race.config.grid_offset_m == 1.4
        actions = np.zeros((2, 2))
        _press(kb, KEY_UP, KEY_UP, KEY_UP, KEY_UP)
        for _ in range(50):
            agent_actions(core, agents, actions)
            core.step(actions)
        assert actions[0].tolist() == [1.0, 0.0]
        assert core.race.records[0].progress > 5.0  # full throttle for 1 s moved car 0
        texts = viewer.overlay_texts(core, list(setup.agents), kb, 0)
        (_, _, left, right), (_, _, st_left, st_right) = texts[:2]
        rows = dict(zip(left.splitlines(), right.splitlines()))
        assert rows["lap"] == "1/2" and rows["race time"].strip() == "1.00 s"
        assert rows["throttle / steer"] == "+1.00 / +0.00"
        assert rows["racing line"].strip().endswith("s") and rows["best lap"] == "-"
        assert {ln.split()[1] for ln in st_left.splitlines()} == {"you", "lqr"}
        assert len(texts) == 3 and "throttle" in texts[2][3]  # the keys, bottom left
    finally:
        core.close()


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="needs xvfb-run (package xvfb)")
def test_view_opens_a_real_window_under_xvfb():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 1280x720x24", sys.executable, "-m", "mjrace", "view",
           "--track", "oval", "--agents", "human,lqr", "--laps", "1", "--max-time", "1.0"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert out.returncode == 0, out.stderr
    assert "human" in out.stdout and "lqr" in out.stdout
    assert "s of race in" in out.stdout
