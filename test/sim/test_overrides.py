"""The demos' shared ``-p NAME:=VALUE`` parser for sim_node (sim/overrides.py): rcl's typing of a
value, the table's checks, and errors that name the bad item."""
from __future__ import annotations

import re

import pytest
from hypothesis import given, settings, strategies as st

from hsv_rom_sim.sim.config import PARAMETERS, ParameterError
from hsv_rom_sim.sim.overrides import parse_sim_params, ros_value

NAMES = {p.name for p in PARAMETERS}


def test_good_items_are_typed_as_sim_node_declares_them() -> None:
    got = parse_sim_params(["turbulence:=moderate", "turbulence_seed:=7", "imu_gyro_noise_density:=1e-4",
                            "imu_gyro_bias:=1", 'gusts:=["w,3.0,150,1.0"]', "wind_ned_mps:=[0, 10, 0]",
                            "initial_state.q:=0.01", "record:=false"])
    assert {p.name: p.value for p in got} == {
        "turbulence": "moderate", "turbulence_seed": 7, "imu_gyro_noise_density": 1e-4, "imu_gyro_bias": 1.0,
        "gusts": ["w,3.0,150,1.0"], "wind_ned_mps": [0.0, 10.0, 0.0], "initial_state.q": 0.01,
        "record": False}
    assert got[0].ros_args == ["-p", "turbulence:=moderate"]        # passed on as given


def test_ros_value_types_as_rcl() -> None:
    assert ros_value("true") is True and ros_value("off") is False
    assert ros_value("3") == 3 and isinstance(ros_value("3"), int)
    assert ros_value("1e-4") == 1e-4 and ros_value("'12'") == "12" and ros_value("abc") == "abc"
    assert ros_value("[a, 'b,c', 2]") == ["a", "b,c", 2]


@pytest.mark.parametrize("item, why", [
    ("turbulence=moderate", "expected NAME:=VALUE"),
    (":=3", "expected NAME:=VALUE"),
    ("turbulance:=moderate", "no parameter 'turbulance'; did you mean turbulence"),
    ("turbulence:=huge", "must be one of"),
    ("imu_gyro_noise_density:=-1e-3", r"imu_gyro_noise_density: must be in \[0, 1\]"),
    ("turbulence_seed:=1.5", "expected an integer"),
    ('gusts:=["x,1,2,3"]', r"gusts\[0\]"),
    ("wind_ned_mps:=[1, 2]", "expected 3 numbers"),
    ("wind_ned_mps:=[1, [2], 3]", "flat list"),
    ("initial_state.q:=fast", "initial_state.q: expected a finite number"),
    ("publish_rate_hz:=300.0", "whole number"),          # 500 / 300: the rules between parameters
    ("bag_directory:=/tmp", "set by this program .use --out."),
])
def test_bad_items_name_the_item(item: str, why: str) -> None:
    with pytest.raises(ParameterError, match=re.escape(f"--sim-param {item!r}") + ".*" + why):
        parse_sim_params(["turbulence:=light", item], reserved={"bag_directory": "use --out"})


def test_the_callers_settings_are_checked_with_each_item() -> None:
    base = {"step_rate_hz": 1000.0, "publish_rate_hz": 1000.0}
    parse_sim_params(["envelope_policy:=warn"], base=base)
    with pytest.raises(ParameterError, match="'stepper_priority:=5'.*real_time_factor 0"):
        parse_sim_params(["real_time_factor:=0", "stepper_priority:=5"], base=base)


@settings(max_examples=60, deadline=None)
@given(text=st.text(min_size=0, max_size=20).filter(lambda s: ":=" not in s))
def test_an_item_without_the_separator_is_refused_by_name(text: str) -> None:
    with pytest.raises(ParameterError, match=re.escape(repr(text))):
        parse_sim_params([text])


@settings(max_examples=60, deadline=None)
@given(name=st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=24)
       .filter(lambda s: s not in NAMES and not s.startswith("initial_state.")),
       value=st.sampled_from(["1", "x", "[1, 2]", "true"]))
def test_an_unknown_name_is_refused_by_name(name: str, value: str) -> None:
    with pytest.raises(ParameterError, match=re.escape(f"no parameter {name!r}")):
        parse_sim_params([f"{name}:={value}"])


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(["imu_gyro_noise_density", "imu_gyro_bias_sigma", "imu_accel_bias_walk"]),
       x=st.floats(max_value=-1e-12, min_value=-1e6, allow_nan=False))
def test_a_negative_sensor_error_is_refused_by_name(name: str, x: float) -> None:
    item = f"{name}:={x!r}"
    with pytest.raises(ParameterError, match=re.escape(f"--sim-param {item!r}: parameter {name}: must be in")):
        parse_sim_params([item])


def test_both_demos_refuse_a_bad_item_before_starting_a_node(capsys) -> None:
    """The manoeuvre demo and the closed-loop demo share the parser: exit 2, the item named."""
    from hsv_rom_sim import demo, demo_closed_loop
    assert demo_closed_loop.main(["-p", "turbulence:=severe", "-p", "imu_gyro_bias:=x"]) == 2
    assert "--sim-param 'imu_gyro_bias:=x': parameter imu_gyro_bias: expected a number" in capsys.readouterr().err
    assert demo_closed_loop.main(["-p", "step_on_command:=false"]) == 2
    assert "step_on_command is set by this program" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        demo.main(["-p", "turbulence:=stormy"])
    assert e.value.code == 2
    assert "--sim-param 'turbulence:=stormy'" in capsys.readouterr().err
