"""The MuJoCo car follows the reference ODE; CLI of the car command group."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mjrace.cli import main
from mjrace.sim.validate import (
    MANEUVERS,
    ValidationConfig,
    compare,
    maneuver,
    mujoco_trajectory,
    reference_trajectory,
    validate_car,
)
from mjrace.vehicle import car_names, load_car


def test_h2h_follows_reference_on_all_maneuvers() -> None:
    r = validate_car("h2h")
    assert r["passed"], r
    assert set(r["maneuvers"]) == set(MANEUVERS)
    for name, m in r["maneuvers"].items():
        assert m["position_error_rel"] <= 0.02 and m["yaw_rate_error_rel"] <= 0.05, name
        assert m["distance_m"] > 1.0
    # the steering manoeuvres actually turn the car
    assert r["maneuvers"]["step_steer"]["peak_yaw_rate"] > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("car", ["orca", "formula"])
def test_other_shipped_cars_follow_reference(car) -> None:
    r = validate_car(car)
    assert r["passed"], json.dumps(r, indent=1)


def test_comparison_detects_a_wrong_model() -> None:
    """The check can fail: a car with 30 % more mass in MuJoCo misses the reference."""
    cfg = ValidationConfig(duration=2.0)
    p = load_car("h2h")
    heavier = type(p)(**{**p.to_dict(), "m": 1.3 * p.m, "I_z": 1.3 * p.I_z})
    pose, acts = maneuver("step_steer", p, cfg)
    ref = reference_trajectory(p, pose, acts, cfg)
    sim = mujoco_trajectory(heavier, pose, acts, cfg)
    r = compare(sim, ref)
    assert r["position_error_rel"] > 0.02 or r["yaw_rate_error_rel"] > 0.05


def test_reference_handles_standstill_and_reverse() -> None:
    cfg = ValidationConfig()
    for car in car_names():
        p = load_car(car)
        for name in ("throttle", "braking"):
            pose, acts = maneuver(name, p, cfg)
            ref = reference_trajectory(p, pose, acts, cfg)
            assert np.isfinite(ref).all()
            if name == "braking":
                assert ref[:, 3].min() < 0 < ref[0, 3]  # stopped and reversed
    with pytest.raises(ValueError, match="manoeuvre"):
        maneuver("donut", load_car("h2h"), cfg)


def test_cli_validate_prints_json(capsys) -> None:
    assert main(["car", "validate", "--car", "h2h"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["passed"] and out["cars"][0]["car"] == "h2h"
    assert out["cars"][0]["physics_dt"] == load_car("h2h").physics_dt


def test_cli_list_show_and_errors(capsys) -> None:
    assert main(["car", "list"]) == 0
    assert "h2h" in json.loads(capsys.readouterr().out)
    assert main(["car", "show", "orca"]) == 0
    assert json.loads(capsys.readouterr().out)["m"] == pytest.approx(0.041)
    assert main(["car", "show", "nope"]) == 2
    assert "valid cars" in capsys.readouterr().err


def test_cli_plot_tire(tmp_path, capsys) -> None:
    out = tmp_path / "tire.png"
    assert main(["car", "plot-tire", "--car", "h2h", "--out", str(out), "--t-s", "0", "1"]) == 0
    assert out.stat().st_size > 1000
    assert json.loads(capsys.readouterr().out)["t_s"] == [0.0, 1.0]
    assert main(["car", "plot-tire", "--out", str(out), "--t-s", "2"]) == 2
