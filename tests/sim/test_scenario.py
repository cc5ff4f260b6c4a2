"""Scenario files: the shipped ones, and every validation error naming file and field."""

import math

import pytest

from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import ScenarioError, load_scenario

BASE = """
name = "custom"
[area]
x_min = 0.0
x_max = 500.0
y_min = 0.0
y_max = 500.0
[start]
altitude = {altitude}
[target]
x = {tx}
y = 400.0
[wind]
x = -2.0
y = -1.0
[[no_fly_zones]]
x = {zx}
y = 200.0
radius = {radius}
{extra}
"""


def write(tmp_path, altitude="500.0", tx="400.0", zx="100.0", radius="50.0", extra="", text=None):
    p = tmp_path / "scn.toml"
    p.write_text(text if text is not None else BASE.format(altitude=altitude, tx=tx, zx=zx, radius=radius, extra=extra))
    return p


def test_shipped_scenarios():
    env1, env2 = load_scenario("env1"), load_scenario("env2")
    assert env1.wind == (0.0, 0.0) and env2.wind == (-2.0, -1.0)
    assert [(z.x, z.y, z.radius) for z in env1.zones] == [(100, 200, 50), (250, 400, 50), (300, 100, 50)]
    assert [(z.x, z.y) for z in env2.zones] == [(400, 100), (200, 200), (300, 400)]
    assert env1.target == (400.0, 400.0) and env1.altitude == 500.0 and env1.area == (0, 500, 0, 500)


def test_user_file_works_like_a_name(tmp_path):
    p = write(tmp_path)
    sc = load_scenario(p)
    assert sc.name == "custom" and len(sc.zones) == 1
    params = env.make_params(str(p))
    assert params.zones.shape[0] >= env.N_ZONE_OBS


@pytest.mark.parametrize(
    "kwargs,field,problem",
    [
        (dict(extra="colour = 'red'"), "no_fly_zones[0].colour", "unknown key"),
        (dict(extra="[vehicle]\nwingspan = 3.0"), "vehicle.wingspan", "unknown key"),
        (dict(tx='"far"'), "target.x", "must be a number"),
        (dict(radius="0.0"), "no_fly_zones[0].radius", "must be > 0"),
        (dict(radius="-5.0"), "no_fly_zones[0].radius", "must be > 0"),
        (dict(zx="600.0"), "no_fly_zones[0]", "outside the area"),
        (dict(tx="700.0"), "target", "outside the area"),
        (
            dict(tx="100.0", extra="[[no_fly_zones]]\nx = 100.0\ny = 400.0\nradius = 30.0"),
            "target",
            "inside no_fly_zones[1]",
        ),
        (dict(altitude="0.0"), "start.altitude", "must be > 0"),
        (dict(altitude="-10.0"), "start.altitude", "must be > 0"),
        (dict(altitude="nan"), "start.altitude", "finite"),
        (dict(radius="inf"), "no_fly_zones[0].radius", "finite"),
        (dict(tx="-inf"), "target.x", "finite"),
        (dict(extra="[reward]\nK = 40.0"), "reward.K", "> 50"),
        (dict(extra="[reward]\nM = 5.0"), "reward.M", "< 0"),
        (dict(extra="[reward]\nwind_aware = 1"), "reward.wind_aware", "true or false"),
    ],
)
def test_validation_errors_name_file_and_field(tmp_path, kwargs, field, problem):
    p = write(tmp_path, **kwargs)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    msg = str(exc.value)
    assert str(p) in msg
    assert f"'{field}'" in msg, msg
    assert problem in msg, msg


def test_unknown_top_level_key(tmp_path):
    p = write(
        tmp_path,
        text="colour = 'red'\n" + BASE.format(altitude="500.0", tx="400.0", zx="100.0", radius="50.0", extra=""),
    )
    with pytest.raises(ScenarioError, match="field 'colour': unknown key") as exc:
        load_scenario(p)
    assert str(p) in str(exc.value)


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such file") as exc:
        load_scenario(tmp_path / "nope.toml")
    assert "nope.toml" in str(exc.value)
    with pytest.raises(ScenarioError, match="env3"):
        load_scenario("env3")


def test_bad_toml(tmp_path):
    p = write(tmp_path, text="[area\nx_min = 0")
    with pytest.raises(ScenarioError, match="not valid TOML") as exc:
        load_scenario(p)
    assert str(p) in str(exc.value)


def test_missing_required_table(tmp_path):
    p = write(tmp_path, text="[area]\nx_min = 0.0\nx_max = 1.0\ny_min = 0.0\ny_max = 1.0\n[target]\nx = 0.5\ny = 0.5\n")
    with pytest.raises(ScenarioError, match="'start'.*missing"):
        load_scenario(p)


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)
    assert math.isclose(load_scenario("env1").flight_time, 500 / 3.7)


@pytest.mark.parametrize(
    "name", ["/../../../x/ESCAPED", "../up", "a/b", "..", ".hidden", "tab\there", "nul\x00x", "x" * 101, ""]
)
def test_a_name_that_would_escape_the_output_folder_is_refused(tmp_path, name):
    text = BASE.format(altitude=500.0, tx=400.0, zx=100.0, radius=50.0, extra="").replace(
        'name = "custom"', f"name = {name!r}".replace("'", '"').replace("\t", "\\t").replace("\\x00", "\\u0000")
    )
    path = tmp_path / "named.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match="field 'name'") as exc:
        load_scenario(path)
    assert str(path) in str(exc.value)


def test_an_ordinary_name_is_kept(tmp_path):
    path = tmp_path / "named.toml"
    path.write_text(
        BASE.format(altitude=500.0, tx=400.0, zx=100.0, radius=50.0, extra="").replace("custom", "Drop zone-2_b")
    )
    assert load_scenario(path).name == "Drop zone-2_b"
