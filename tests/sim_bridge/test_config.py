"""Bad sim config -> a typed error at load/construction that names the key, the value and what is allowed."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import yaml

from planner.errors import ConfigError
from sim_bridge.config import DEFAULT_SIM_CONFIG, config_from_dict, load_sim_config
from sim_bridge.errors import CameraCannotSeeNeedle
from sim_bridge.scene import arena_element


@pytest.fixture(scope="module")
def doc():
    with DEFAULT_SIM_CONFIG.open() as f:
        return yaml.safe_load(f)


def _err(doc, edit) -> ConfigError:
    d = copy.deepcopy(doc)
    edit(d)
    with pytest.raises(ConfigError) as exc:
        _build(d)
    return exc.value


def _build(d) -> None:
    arena_element(config_from_dict(d))


def test_default_and_gap_configs_load():
    cfg = load_sim_config()
    assert cfg.reality_gap.is_zero
    assert cfg.physics.substeps == 2
    gap = load_sim_config("sim_gap.yaml")
    assert not gap.reality_gap.is_zero
    assert gap.physics == cfg.physics  # inherited from the base file
    assert gap.camera.faults.seed == 1  # overridden by it


def test_derived_values(doc):
    cfg = load_sim_config()
    assert cfg.camera.fovy == math.radians(doc["camera"]["fovy_deg"])  # *_deg keys: radians as a property
    assert cfg.arm.jaw.initial_angle == math.radians(doc["arm"]["jaw"]["initial_angle_deg"])
    assert cfg.arm.link_names == tuple(doc["arm"]["links"])
    assert cfg.arm.links[2].kp == doc["arm"]["links"]["insertion"]["kp"]
    T = cfg.needle.T_world_needle  # {position, z_axis, x_axis} -> 4x4
    np.testing.assert_allclose(T[:3, 3], doc["needle"]["T_world_needle"]["position"])
    np.testing.assert_allclose(T[:3, 2], np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0))
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    L = cfg.camera.T_world_left  # the file's `pose`, looking at its point
    target = np.array(doc["camera"]["pose"]["look_at"]) - L[:3, 3]
    np.testing.assert_allclose(L[:3, 2], target / np.linalg.norm(target))


def test_replace_keeps_derived_values_and_revalidates():
    cfg = load_sim_config()
    faults = dataclasses.replace(cfg.camera.faults, latency=0.1)
    cam = dataclasses.replace(cfg.camera, faults=faults)
    assert cam.fovy == cfg.camera.fovy
    assert cam.T_world_left is cfg.camera.T_world_left
    with pytest.raises(ConfigError) as exc:
        dataclasses.replace(cfg.camera.faults, drop_probability=0.95)
    assert (exc.value.key_path, exc.value.value, exc.value.allowed) == ("drop_probability", 0.95,
                                                                         "a number in [0, 0.9]")


def test_unknown_key_is_named(doc):
    e = _err(doc, lambda d: d["needle"].update(colour="red"))
    assert (e.key_path, e.value) == ("needle.colour", "red")
    assert e.allowed.startswith("one of the known keys ['radius', 'wire_diameter', ")


def test_unknown_top_level_section_is_named(doc):
    assert _err(doc, lambda d: d.update(robot={"name": "ur5"})).key_path == "robot"
    assert _err(doc, lambda d: d.update(source="me")).key_path == "source"  # set by the loader only


def test_missing_key_is_named(doc):
    e = _err(doc, lambda d: d["camera"].pop("baseline"))
    assert (e.key_path, e.value, e.allowed) == ("camera.baseline", None, "a value (this key is required)")


def test_out_of_range_is_named_with_its_range(doc):
    e = _err(doc, lambda d: d["camera"]["faults"].update(drop_probability=1.5))
    assert (e.key_path, e.value, e.allowed) == ("camera.faults.drop_probability", 1.5, "a number in [0, 0.9]")
    e = _err(doc, lambda d: d["needle"]["markers"].update(rgba=[0.1, 0.8, 2.0, 1.0]))
    assert (e.key_path, e.value, e.allowed) == ("needle.markers.rgba[2]", 2.0, "a number in [0, 1]")
    e = _err(doc, lambda d: d["reality_gap"].update(joint_offsets=[0.0] * 5))
    assert (e.key_path, e.allowed) == ("reality_gap.joint_offsets", "a list of 6 finite numbers")


def test_impossible_needle_geometry(doc):
    e = _err(doc, lambda d: d["needle"].update(wire_diameter=0.004))
    assert e.key_path == "needle.wire_diameter"
    assert "0.2 x radius" in str(e)
    e = _err(doc, lambda d: d["needle"]["markers"].update(diameter=0.0005))
    assert e.key_path == "needle.markers.diameter"


def test_markers_must_be_three_increasing_fractions(doc):
    e = _err(doc, lambda d: d["needle"]["markers"].update(arc_fractions_from_tip=[0.5, 0.2, 0.8]))
    assert e.key_path == "needle.markers.arc_fractions_from_tip"


def test_contact_rules(doc):
    assert _err(doc, lambda d: d["contact"].update(condim=2)).key_path == "contact.condim"
    assert _err(doc, lambda d: d["contact"].update(solimp=[0.95, 0.99, 0.0])).key_path == "contact.solimp[2]"
    e = _err(doc, lambda d: d["contact"].update(cone="round"))
    assert e.allowed == "one of ['elliptic', 'pyramidal']"


def test_control_period_must_be_whole_timesteps(doc):
    assert _err(doc, lambda d: d["physics"].update(control_rate=333)).key_path == "physics.control_rate"


def test_timestep_above_one_millisecond_is_refused(doc):
    assert _err(doc, lambda d: d["physics"].update(timestep=0.002)).key_path == "physics.timestep"


def test_pose_axes(doc):
    e = _err(doc, lambda d: d["arm"]["T_world_rc"].update(x_axis=[1.0, 0.2, 2.0]))  # parallel to z_axis
    assert e.key_path == "arm.T_world_rc.x_axis"
    assert _err(doc, lambda d: d["workspace"]["T_world_ws"].update(z_axis=[0, 0, 0])).key_path == \
        "workspace.T_world_ws.z_axis"
    assert _err(doc, lambda d: d["needle"]["T_world_needle"].pop("position")).key_path == \
        "needle.T_world_needle.position"


def test_camera_that_cannot_see_the_needle(doc):
    def look_away(d):
        d["camera"]["pose"]["look_at"] = [0.3, 0.3, 0.3]

    e = _err(doc, look_away)
    assert isinstance(e, CameraCannotSeeNeedle)
    assert e.key_path == "camera.pose"


def test_camera_looking_along_up_is_refused(doc):
    def straight_down(d):
        d["camera"]["pose"].update(position=[0.06, 0.06, 0.2], look_at=[0.06, 0.06, 0.0], up=[0, 0, 1])

    assert _err(doc, straight_down).key_path == "camera.pose.look_at"


def test_wrong_type_is_named(doc):
    e = _err(doc, lambda d: d["arm"]["links"]["insertion"].update(kp="stiff"))
    assert (e.key_path, e.value, e.allowed) == ("arm.links.insertion.kp", "stiff", "a number > 0")
    assert _err(doc, lambda d: d["camera"].update(shadows="yes")).allowed == "true or false"
    assert _err(doc, lambda d: d["needle"].update(segments=24.0)).key_path == "needle.segments"


def test_links_are_one_per_joint(doc):
    assert _err(doc, lambda d: d["arm"]["links"].pop("wrist_yaw")).key_path == "arm.links"
    assert _err(doc, lambda d: d["arm"].update(link_names=["a"])).key_path == "arm.link_names"
    assert _err(doc, lambda d: d["arm"].update(kinematics="no_such_psm.yaml")).key_path == "arm.kinematics"


def test_base_override_of_unknown_key_is_refused(tmp_path):
    p = tmp_path / "sim_bad.yaml"
    p.write_text(f"base: {DEFAULT_SIM_CONFIG}\nneedle:\n  radius_mm: 12\n")
    with pytest.raises(ConfigError) as exc:
        load_sim_config(p)
    assert exc.value.key_path == "needle.radius_mm"


def test_base_override_is_validated_and_a_missing_base_is_named(tmp_path):
    p = tmp_path / "sim_over.yaml"
    p.write_text(f"base: {DEFAULT_SIM_CONFIG}\ncamera:\n  width: 8\n")
    with pytest.raises(ConfigError) as exc:
        load_sim_config(p)
    assert (exc.value.key_path, exc.value.value) == ("camera.width", 8)
    p.write_text("base: no_such_base.yaml\n")
    with pytest.raises(ConfigError, match=r"no_such_base\.yaml.*an existing sim config file"):
        load_sim_config(p)
