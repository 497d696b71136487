"""Car parameter files, the tire model and the curriculum transform."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from mjrace.errors import CarConfigError, UnknownNameError
from mjrace.vehicle import CarParams, car_names, load_car
from mjrace.vehicle.params import CARS_DIR
from mjrace.vehicle.tire import curriculum_tire, pacejka, peak_slip


def test_shipped_cars_load_with_design_values() -> None:
    assert {"h2h", "orca", "formula"} <= set(car_names())
    h = load_car("h2h")
    assert (h.m, h.I_z, h.l_f, h.l_r) == (1.0, 0.0488, 0.3125, 0.3125)
    assert (h.B_f, h.C_f, h.D_f, h.C_m1, h.C_m2, h.v_kin) == (4.0, 1.5, 10.0, 15.0, 0.25, 3.0)
    o = load_car("orca")
    assert o.I_z == pytest.approx(27.8e-6) and o.D_r == pytest.approx(0.1737)
    f = load_car("formula")
    assert 1000 <= f.m <= 1500 and f.width == 2.0 and f.v_max == 70.0
    for name in car_names():
        p = load_car(name)
        assert p.name == name and p.source, name
        text = (CARS_DIR / f"{name}.yaml").read_text()
        assert "Source" in text or "source" in text


def test_load_by_path_and_passthrough(tmp_path) -> None:
    data = load_car("h2h").to_dict()
    data.pop("name")
    path = tmp_path / "mine.yaml"
    path.write_text(yaml.safe_dump(data))
    p = load_car(path)
    assert p.name == "mine" and p.m == 1.0
    assert load_car(p) is p


def test_unknown_name_lists_valid() -> None:
    with pytest.raises(UnknownNameError, match="h2h"):
        load_car("no_such_car")


@pytest.mark.parametrize(
    "change, field",
    [
        ({"m": -1.0}, "m"),
        ({"I_z": 0.0}, "I_z"),
        ({"C_d": -0.1}, "C_d"),
        ({"delta_max": 2.0}, "delta_max"),
        ({"v_kin_min": 5.0}, "v_kin_min"),
        ({"v_limit": -1.0}, "v_limit"),
        ({"v_limit": 0.5, "v_limit_band": 1.0}, "v_limit"),
        ({"v_limit_band": 0.0}, "v_limit_band"),
        ({"m": "heavy"}, "m"),
        ({"bogus": 1.0}, "bogus"),
    ],
)
def test_bad_values_name_file_and_field(tmp_path, change, field) -> None:
    data = load_car("h2h").to_dict()
    data.update(change)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(CarConfigError) as err:
        load_car(path)
    assert str(path) in str(err.value) and field in str(err.value)


def test_missing_field_and_bad_yaml(tmp_path) -> None:
    data = load_car("h2h").to_dict()
    del data["D_r"]
    path = tmp_path / "missing.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(CarConfigError, match="D_r"):
        load_car(path)
    bad = tmp_path / "broken.yaml"
    bad.write_text("m: [1, 2\n")
    with pytest.raises(CarConfigError, match="broken.yaml"):
        load_car(bad)
    with pytest.raises(CarConfigError, match="not found"):
        load_car(tmp_path / "absent.yaml")


def test_direct_construction_is_validated() -> None:
    data = load_car("h2h").to_dict()
    data["m"] = -2.0
    with pytest.raises(CarConfigError, match="'m'"):
        CarParams(**data)


def test_pacejka_scalar_and_array_agree() -> None:
    alpha = np.linspace(-0.5, 0.5, 11)
    arr = pacejka(alpha, 4.0, 1.5, 10.0)
    assert np.allclose(arr, [pacejka(float(a), 4.0, 1.5, 10.0) for a in alpha])
    assert np.allclose(arr, -arr[::-1])  # odd
    a_pk = peak_slip(4.0, 1.5)
    assert pacejka(a_pk, 4.0, 1.5, 10.0) == pytest.approx(10.0)
    assert pacejka(a_pk * 0.9, 4.0, 1.5, 10.0) < 10.0


@pytest.mark.parametrize("t_s", [0.0, 0.25, 0.5, 0.9, 1.0])
def test_curriculum_keeps_scaled_cornering_stiffness(t_s) -> None:
    B0, C0, D0 = 4.0, 1.5, 10.0
    B, C, D = curriculum_tire(B0, C0, D0, t_s)
    k = 2.0 ** (1.0 - t_s)
    assert D == pytest.approx(k * D0)
    assert C == pytest.approx(C0 ** (2.0 ** (t_s - 1.0)))
    assert B * C * D == pytest.approx(k * B0 * C0 * D0)
    # slope of the curve at zero slip equals B C D
    h = 1e-6
    assert (pacejka(h, B, C, D) - pacejka(-h, B, C, D)) / (2 * h) == pytest.approx(B * C * D, rel=1e-6)


def test_curriculum_endpoints_and_bounds() -> None:
    assert curriculum_tire(4.0, 1.5, 10.0, 1.0) == pytest.approx((4.0, 1.5, 10.0))
    B, C, D = curriculum_tire(4.0, 1.5, 10.0, 0.0)
    assert D == pytest.approx(20.0) and C == pytest.approx(math.sqrt(1.5))
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="t_s"):
            curriculum_tire(4.0, 1.5, 10.0, bad)


def test_with_tire_scale_copies() -> None:
    p = load_car("h2h")
    q = p.with_tire_scale(0.0)
    assert q.D_f == pytest.approx(2 * p.D_f) and p.D_f == 10.0
    assert dataclasses.replace(q, B_f=p.B_f, C_f=p.C_f, D_f=p.D_f, B_r=p.B_r, C_r=p.C_r, D_r=p.D_r) == p
