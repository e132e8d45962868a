"""Behaviour of model/: the robot and scenario files load, and bad ones fail clearly."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from model.config_file import ConfigError, TomlTable
from model.robot import DEFAULT_ROBOT, load_robot
from model.scenario import (
    SCENARIO_DIR,
    CircleReference,
    Load,
    PayloadEvent,
    PolygonReference,
    Push,
    available_scenarios,
    load_scenario,
    load_totals,
    push_totals,
)

ROBOT_TEXT = DEFAULT_ROBOT.read_text(encoding="utf-8")
CIRCLE_TEXT = (SCENARIO_DIR / "circle.toml").read_text(encoding="utf-8")
SQUARE_TEXT = (SCENARIO_DIR / "square.toml").read_text(encoding="utf-8")


def write(tmp_path: Path, text: str, old: str = "", new: str = "", name: str = "bad.toml") -> Path:
    if old:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def robot_error(tmp_path: Path, old: str, new: str) -> str:
    path = write(tmp_path, ROBOT_TEXT, old, new)
    with pytest.raises(ConfigError) as info:
        load_robot(path)
    assert str(info.value).startswith(f"{path}: ")
    return str(info.value)


def scenario_error(tmp_path: Path, text: str, old: str, new: str) -> str:
    path = write(tmp_path, text, old, new)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: ")
    return str(info.value)


# --- the files as shipped ------------------------------------------------------------------------


def test_robot_file_holds_the_paper_values():
    robot = load_robot()
    assert (robot.mass_kg, robot.inertia_kgm2) == (9.0, 5.0)
    assert robot.axle_m == pytest.approx(0.306)
    assert (robot.wheel_radius_m, robot.gear_ratio, robot.supply_V, robot.encoder_cpr) == (
        0.052,
        147,
        24,
        600,
    )
    assert robot.com_offset_m == 0.0
    assert robot.weights == (9.0, 5.0, 0.0)
    assert robot.source == "config/robot.toml"


def test_motor_speed_at_the_rated_torque_on_24_V_is_within_10_percent_of_3000_rpm():
    robot = load_robot()
    rpm = robot.motor_speed_rad_s(robot.rated_torque_Nm) * 60.0 / (2.0 * math.pi)
    assert rpm == pytest.approx(robot.rated_speed_rpm, rel=0.10)
    assert rpm == pytest.approx(3220, abs=1)  # the figure written in config/robot.toml


def test_no_load_speed_and_stall_torque_are_as_documented():
    robot = load_robot()
    assert robot.no_load_speed_rad_s * 60.0 / (2.0 * math.pi) == pytest.approx(4167, abs=1)
    assert robot.stall_torque_Nm == pytest.approx(0.088)


def test_motor_constants_of_equation_21():
    robot = load_robot()
    assert robot.torque_gain == pytest.approx(147 * 0.055 / 15)
    assert robot.damping == pytest.approx(147**2 * 0.055 * 0.055 / 15)
    assert robot.translational_time_constant_s == pytest.approx(2.79e-3, rel=1e-3)


def test_circle_scenario_holds_the_paper_set_up():
    sc = load_scenario("circle")
    assert isinstance(sc.reference, CircleReference)
    assert (sc.reference.speed_m_s, sc.reference.omega_rad_s) == (0.05, 0.05)
    assert sc.reference_initial_pose.as_tuple() == (1.0, 0.0, math.pi / 2)
    assert sc.robot_initial_pose.as_tuple() == (1.1, 0.0, math.pi / 2)
    assert (sc.disturbance.amplitude, sc.disturbance.frequency_rad_s) == (0.1, 2.0)
    assert sc.disturbance.at(math.pi / 4) == pytest.approx(0.1)
    assert [(e.t_s, e.added_mass_kg) for e in sc.payload] == [(60.0, 1.5)]
    assert (sc.duration_s, sc.seed, sc.floor.mu) == (140.0, 0, 0.8)


def test_square_scenario_runs_a_3_m_square_counter_clockwise_from_3_0():
    sc = load_scenario("square")
    ref = sc.reference
    assert isinstance(ref, PolygonReference)
    assert set(ref.vertices_m) == {(0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0)}
    assert ref.length_m == 12.0
    area2 = sum(a[0] * b[1] - b[0] * a[1] for a, b in ref.edges())
    assert area2 == 18.0  # positive signed area: counter-clockwise
    assert ref.start_pose().as_tuple() == (3.0, 0.0, math.pi / 2)
    assert sc.robot_initial_pose.as_tuple() == (3.2, 0.0, math.pi / 2)
    assert (sc.payload, sc.duration_s) == ((), 250.0)


def test_experiment_scenario_adds_2_kg_at_95_s_without_injected_disturbance():
    sc = load_scenario("experiment")
    assert sc.payload == (PayloadEvent(95.0, 2.0),)
    assert (sc.duration_s, sc.disturbance.amplitude) == (180.0, 0.0)
    assert sc.robot_initial_pose.as_tuple() == load_scenario("circle").robot_initial_pose.as_tuple()


def test_a_bare_name_and_a_path_load_the_same_scenario():
    assert load_scenario("circle") == load_scenario(SCENARIO_DIR / "circle.toml")
    assert load_scenario("square") == load_scenario(str(SCENARIO_DIR / "square.toml"))
    assert {"circle", "square"} <= set(available_scenarios())


def test_optional_tables_default_to_no_disturbance_no_payload_no_floor(tmp_path):
    text = CIRCLE_TEXT.split("\n[disturbance]\n")[0]
    sc = load_scenario(write(tmp_path, text.replace("seed = 0\n", "")))
    assert (sc.disturbance.amplitude, sc.payload, sc.floor, sc.seed) == (0.0, (), None, 0)


# --- bad input: a ConfigError naming the file and the field ---------------------------------------


def test_missing_file_is_reported(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: file not found"):
        load_robot(tmp_path / "nope.toml")


def test_toml_syntax_error_gives_the_line(tmp_path):
    message = robot_error(tmp_path, "ra_ohm = 15.0", "ra_ohm = = 15")
    line = next(i for i, s in enumerate(ROBOT_TEXT.splitlines(), 1) if s.startswith("ra_ohm"))
    assert "TOML syntax error" in message and f"line {line}" in message


def test_negative_resistance_is_out_of_range(tmp_path):
    message = robot_error(tmp_path, "ra_ohm = 15.0", "ra_ohm = -3")
    assert message.endswith("motor.ra_ohm must be a positive number, got -3")


def test_missing_key_is_named_with_its_table(tmp_path):
    message = robot_error(tmp_path, "kb_V_s_per_rad = 0.055\n", "")
    assert message.endswith("motor.kb_V_s_per_rad is missing")


def test_misspelt_key_is_reported_with_a_suggestion(tmp_path):
    message = robot_error(tmp_path, "ra_ohm = 15.0", "ra_ohm = 15.0\nra_ohms = 15.0")
    assert message.endswith("unknown key motor.ra_ohms; did you mean 'ra_ohm'?")


def test_misspelt_required_key_points_at_the_typo(tmp_path):
    message = robot_error(tmp_path, "ra_ohm = 15.0", "ra_ohms = 15.0")
    assert "motor.ra_ohm is missing (there is an unknown key motor.ra_ohms" in message


def test_unknown_table_is_reported(tmp_path):
    message = robot_error(tmp_path, "[encoder]", "[battery]\nvoltage_V = 24\n\n[encoder]")
    assert "unknown key battery" in message


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ("mass_kg = 9.0", 'mass_kg = "9"', "robot.mass_kg must be a positive number, got '9' (str)"),
        ("mass_kg = 9.0", "mass_kg = true", "robot.mass_kg must be a positive number, got True (bool)"),
        ("mass_kg = 9.0", "mass_kg = nan", "robot.mass_kg must be a finite number, got nan"),
        ("supply_V = 24.0", "supply_V = inf", "motor.supply_V must be a finite number, got inf"),
        (
            "encoder_cpr = 600",
            "encoder_cpr = 600.5",
            "encoder.encoder_cpr must be an integer, got 600.5 (float)",
        ),
        ("encoder_cpr = 600", "encoder_cpr = 0", "encoder.encoder_cpr must be an integer >= 1, got 0"),
        ("com_offset_m = 0.0", "com_offset_m = -0.1", "robot.com_offset_m must be a non-negative number"),
        ("com_offset_m = 0.0", "com_offset_m = 1.0", "robot.com_offset_m must be below sqrt(I/m) = 0.7454 m"),
    ],
)
def test_wrong_type_or_value_names_the_field(tmp_path, old, new, expected):
    assert expected in robot_error(tmp_path, old, new)


def test_a_table_given_as_a_value_is_reported(tmp_path):
    path = write(tmp_path, "motor = 3\n" + ROBOT_TEXT.replace("[motor]", "[motor_x]"))
    with pytest.raises(ConfigError, match=r"bad\.toml: motor must be a table, got 3 \(int\)"):
        load_robot(path)


def test_unknown_scenario_name_suggests_the_closest_and_lists_the_available_ones():
    with pytest.raises(
        ConfigError,
        match=r"unknown scenario 'circel'; did you mean 'circle'\? \(available in scenarios/: .*circle.*square",
    ):
        load_scenario("circel")
    with pytest.raises(ConfigError) as exc:
        load_scenario("zzzz")
    assert "did you mean" not in str(exc.value) and "available in scenarios/" in str(exc.value)


@pytest.mark.parametrize(
    ("text", "old", "new", "expected"),
    [
        (
            CIRCLE_TEXT,
            '\nkind = "circle"',
            '\nkind = "spiral"',
            "reference.kind must be one of 'circle', 'polygon'",
        ),
        (CIRCLE_TEXT, '\ndirection = "ccw"', '\ndirection = "left"', "reference.direction must be one of"),
        (
            CIRCLE_TEXT,
            "radius_m = 1.0",
            "radius_m = 0",
            "reference.radius_m must be a positive number, got 0",
        ),
        (CIRCLE_TEXT, "center_m = [0.0, 0.0]", "center_m = [0.0]", "reference.center_m must be a pair"),
        (
            CIRCLE_TEXT,
            "x_m = 1.0",
            "x_m = 1.2",
            "reference.initial_pose = (1.2, 0.0, 1.5707963267948966) does",
        ),
        (CIRCLE_TEXT, "x_m = 1.1\n", "", "robot.initial_pose.x_m is missing"),
        (CIRCLE_TEXT, "t_s = 60.0", "t_s = 600.0", "payload[0].t_s must not exceed duration_s = 140.0"),
        (CIRCLE_TEXT, "added_mass_kg = 1.5", "added_mass = 1.5", "payload[0].added_mass_kg is missing"),
        (
            CIRCLE_TEXT,
            "duration_s = 140.0",
            "duration_s = -1",
            "duration_s must be a positive number, got -1",
        ),
        (CIRCLE_TEXT, "seed = 0", "seed = -1", "seed must be an integer >= 0, got -1"),
        (CIRCLE_TEXT, "mu = 0.8", "mu = 0.8\nmuu = 1", "unknown key floor.muu; did you mean 'mu'?"),
        (CIRCLE_TEXT, 'name = "circle"', "name = 3", "name must be a string, got 3 (int)"),
        (CIRCLE_TEXT, "frequency_rad_s = 2.0", "frequency = 2.0", "disturbance.frequency_rad_s is missing"),
        (SQUARE_TEXT, "[0.0, 3.0], [0.0, 0.0]]", "[0.0, 3.0], [0.0, 3.0]]", "vertices 2 and 3 coincide"),
        (SQUARE_TEXT, "[0.0, 3.0], [0.0, 0.0]]", "[0.0, 3.0]]\nclosed_ = 1", "unknown key reference.closed_"),
        (
            SQUARE_TEXT,
            "[[3.0, 0.0], [3.0, 3.0], [0.0, 3.0], [0.0, 0.0]]",
            "[[3.0, 0.0], [3.0, 3.0]]",
            "at least 3",
        ),
        (
            SQUARE_TEXT,
            "[0.0, 3.0], [0.0, 0.0]]",
            '[0.0, 3.0], [0.0, "a"]]',
            "reference.vertices_m[3] must be",
        ),
        (SQUARE_TEXT, "closed = true", "closed = 1", "reference.closed must be true or false, got 1 (int)"),
        (
            SQUARE_TEXT,
            "theta_rad = 1.5707963267948966",
            "theta_rad = 0.0",
            "does not match the start of the polygon",
        ),
    ],
)
def test_bad_scenario_names_the_file_and_the_field(tmp_path, text, old, new, expected):
    assert expected in scenario_error(tmp_path, text, old, new)


def test_open_polygon_needs_only_two_vertices(tmp_path):
    path = write(tmp_path, SQUARE_TEXT, "closed = true", "closed = false")
    sc = load_scenario(path)
    assert sc.reference.closed is False and sc.reference.length_m == 9.0


def test_pushes_are_read_sorted_with_defaults(tmp_path):
    text = CIRCLE_TEXT + "\n[[push]]\nt_s = 30.0\nduration_s = 0.5\ntorque_Nm = 2.0\n"
    text += "\n[[push]]\nt_s = 10.0\nduration_s = 1.0\nforce_N = -20.0\n"
    sc = load_scenario(write(tmp_path, text))
    assert sc.pushes == (Push(10.0, 1.0, force_N=-20.0), Push(30.0, 0.5, torque_Nm=2.0))
    assert push_totals(sc.pushes, 10.5) == (-20.0, 0.0) and push_totals(sc.pushes, 11.0) == (0.0, 0.0)


def test_a_push_without_a_positive_duration_is_refused(tmp_path):
    text = CIRCLE_TEXT + "\n[[push]]\nt_s = 3.0\nduration_s = 0.0\n"
    with pytest.raises(ConfigError, match=r"push.*duration_s must be a positive number"):
        load_scenario(write(tmp_path, text))


def test_loads_are_read_sorted_with_defaults_and_add_up_where_they_overlap(tmp_path):
    text = CIRCLE_TEXT + "\n[[load]]\nt_s = 20.0\nleft_Nm = -0.5\nuntil_s = 30.0\n"
    text += "\n[[load]]\nt_s = 10.0\nright_Nm = 0.25\nleft_Nm = 1.0\n"
    sc = load_scenario(write(tmp_path, text))
    assert sc.loads == (Load(10.0, 0.25, 1.0), Load(20.0, left_Nm=-0.5, until_s=30.0))
    assert sc.loads[0].until_s == math.inf  # to the end of the run
    assert load_totals(sc.loads, 9.9) == (0.0, 0.0)
    assert load_totals(sc.loads, 10.0) == (0.25, 1.0)
    assert load_totals(sc.loads, 25.0) == (0.25, 0.5)
    assert load_totals(sc.loads, 30.0) == (0.25, 1.0)  # until_s is the first moment without it
    assert load_scenario("circle").loads == ()


@pytest.mark.parametrize(
    "table, expected",
    [
        ("t_s = -1.0\nright_Nm = 1.0", "load[0].t_s must be a non-negative number, got -1.0"),
        ("t_s = 141.0", "load[0].t_s must not exceed duration_s = 140.0, got 141.0"),
        ("t_s = 5.0\nuntil_s = 5.0", "load[0].until_s must be after t_s = 5.0, got 5.0"),
        ("t_s = 5.0\nright_Nm = '1'", "load[0].right_Nm must be a number, got '1' (str)"),
        ("t_s = 5.0\nleft_Nm = inf", "load[0].left_Nm must be a finite number, got inf"),
        ("right_Nm = 1.0", "load[0].t_s is missing"),
        ("t_s = 5.0\nright_N = 1.0", "unknown key load[0].right_N; did you mean 'right_Nm'?"),
    ],
)
def test_a_bad_load_names_the_field(tmp_path, table, expected):
    assert expected in scenario_error(tmp_path, CIRCLE_TEXT + f"\n[[load]]\n{table}\n", "", "")


def test_hazards_are_read_with_their_time_windows():
    sc = load_scenario("circle_hazards")
    (patch,) = sc.floor.patches
    assert (patch.mu, patch.from_s, patch.until_s) == (0.1, 20.0, math.inf)
    assert patch.contains(0.0, 1.0) and not patch.contains(1.0, 0.0)
    assert not patch.active(19.9) and patch.active(20.0)
    (box,) = sc.obstacles
    assert (box.center_m, box.size_m, box.from_s, box.until_s) == ((-1.0, 0.0), (0.2, 0.2), 50.0, 90.0)
    assert box.active(50.0) and not box.active(90.0)


def test_an_obstacle_that_ends_before_it_starts_is_refused(tmp_path):
    text = CIRCLE_TEXT + "\n[[obstacle]]\ncenter_m = [0, 0]\nsize_m = [1, 1]\nfrom_s = 5.0\nuntil_s = 5.0\n"
    with pytest.raises(ConfigError, match=r"obstacle\[0\]\.until_s must be after from_s = 5\.0"):
        load_scenario(write(tmp_path, text))


def test_a_missing_key_is_hinted_only_with_a_key_outside_the_schema():
    schema = ("kv", "k", "delta")
    with pytest.raises(ConfigError) as valid_neighbour:
        TomlTable("f.toml", {"k": 20.0, "delta": 0.01}, "proposed", schema).number("kv")
    assert str(valid_neighbour.value) == "f.toml: proposed.kv is missing"  # k is a valid key, not a typo
    with pytest.raises(
        ConfigError, match=r"proposed\.kv is missing \(there is an unknown key proposed\.kvv: a typo\?\)"
    ):
        TomlTable("f.toml", {"k": 20.0, "kvv": 15.0}, "proposed", schema).number("kv")


def test_a_robot_file_missing_a_key_names_no_valid_key_as_its_typo(tmp_path):
    lines = [ln for ln in DEFAULT_ROBOT.read_text().splitlines() if not ln.startswith("rated_torque_Nm =")]
    path = tmp_path / "robot.toml"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError) as exc:  # rated_speed_rpm, read later, is close but valid
        load_robot(path)
    assert "motor.rated_torque_Nm is missing" in str(exc.value) and "typo" not in str(exc.value)
