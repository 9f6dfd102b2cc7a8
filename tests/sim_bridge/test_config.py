"""Bad sim config -> a typed error at load/construction that names the key."""

from __future__ import annotations

import copy

import pytest
import yaml

from sim_bridge.config import DEFAULT_SIM_CONFIG, config_from_dict, load_sim_config
from sim_bridge.errors import CameraCannotSeeNeedle, SimConfigError
from sim_bridge.scene import arena_element


@pytest.fixture(scope="module")
def doc():
    with DEFAULT_SIM_CONFIG.open() as f:
        return yaml.safe_load(f)


def _err(doc, edit) -> SimConfigError:
    d = copy.deepcopy(doc)
    edit(d)
    with pytest.raises(SimConfigError) as exc:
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


def test_unknown_key_is_named(doc):
    e = _err(doc, lambda d: d["needle"].update(colour="red"))
    assert e.key_path == "needle.colour"


def test_unknown_top_level_section_is_named(doc):
    assert _err(doc, lambda d: d.update(robot={"name": "ur5"})).key_path == "robot"


def test_missing_key_is_named(doc):
    assert _err(doc, lambda d: d["camera"].pop("baseline")).key_path == "camera.baseline"


def test_impossible_needle_geometry(doc):
    e = _err(doc, lambda d: d["needle"].update(wire_diameter=0.004))
    assert e.key_path == "needle.wire_diameter"
    assert "0.2 x radius" in str(e)


def test_markers_must_be_three_increasing_fractions(doc):
    e = _err(doc, lambda d: d["needle"]["markers"].update(arc_fractions_from_tip=[0.5, 0.2, 0.8]))
    assert e.key_path == "needle.markers.arc_fractions_from_tip"


def test_control_period_must_be_whole_timesteps(doc):
    assert _err(doc, lambda d: d["physics"].update(control_rate=333)).key_path == "physics.control_rate"


def test_timestep_above_one_millisecond_is_refused(doc):
    assert _err(doc, lambda d: d["physics"].update(timestep=0.002)).key_path == "physics.timestep"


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
    assert _err(doc, lambda d: d["arm"]["links"]["insertion"].update(kp="stiff")).key_path == "arm.links.insertion.kp"


def test_base_override_of_unknown_key_is_refused(tmp_path):
    p = tmp_path / "sim_bad.yaml"
    p.write_text(f"base: {DEFAULT_SIM_CONFIG}\nneedle:\n  radius_mm: 12\n")
    with pytest.raises(SimConfigError) as exc:
        load_sim_config(p)
    assert exc.value.key_path == "needle.radius_mm"
