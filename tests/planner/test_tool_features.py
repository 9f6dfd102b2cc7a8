"""The tool features (issue 15): parsed from the kinematic config into typed values, bad entries refused by
key, and their nominal positions in /rc equal a hand computation, Pinocchio's FK and the point Jacobian."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import yaml

from planner.errors import ConfigError
from planner.kinematics import PSM
from planner.psm_params import DEFAULT_PSM_CONFIG, params_from_dict
from tests.planner.sampling import random_configs

TOL = 1e-12  # [m] the same numbers through a different product order


@pytest.fixture(scope="module")
def doc() -> dict[str, Any]:
    return yaml.safe_load(Path(DEFAULT_PSM_CONFIG).read_text())


def test_default_config_has_the_three_bands_of_issue_15(psm: PSM) -> None:
    f = psm.params.tool_features
    assert [(x.name, x.link) for x in f] == [("shaft_distal", "tool_roll"), ("shaft_proximal", "tool_roll"),
                                             ("clevis", "wrist_pitch")]
    assert [x.length_m for x in f] == [0.003] * 3
    assert [x.diameter_m for x in f] == [0.0086, 0.0086, 0.0042]
    assert not f[0].centre_m.flags.writeable
    assert not f[0].axis.flags.writeable
    assert psm.tool_feature_names == ("shaft_distal", "shaft_proximal", "clevis")


@pytest.mark.parametrize("insertion", [0.0, 0.12])
def test_points_at_a_straight_chain_equal_the_hand_computation(psm: PSM, insertion: float) -> None:
    """Straight chain (all rotations 0): the shaft is along -z_rc and the wrist-pitch axis is at
    z = -(q3 - 0.0156) (docs/psm.md). The shaft bands are 8 and 28 mm behind it (toward the RCM, +z), the
    clevis band half of a6 = 9.1 mm beyond it (toward the tip, -z); every band axis is -z_rc."""
    q = np.array([0.0, 0.0, insertion, 0.0, 0.0, 0.0])
    z_pitch = -(insertion - 0.0156)
    expected = [[0.0, 0.0, z_pitch + 0.008], [0.0, 0.0, z_pitch + 0.028], [0.0, 0.0, z_pitch - 0.00455]]
    np.testing.assert_allclose(psm.tool_feature_points(q), expected, atol=TOL)
    np.testing.assert_allclose(psm.tool_feature_axes(q), [[0.0, 0.0, -1.0]] * 3, atol=TOL)


def test_clevis_band_is_midway_between_the_wrist_axes_and_shaft_bands_on_the_shaft(psm: PSM) -> None:
    for q in random_configs(psm, 50, seed=3, min_insertion=0.0):
        F = psm.link_frames(q)
        p = psm.tool_feature_points(q)
        np.testing.assert_allclose(p[2], 0.5 * (F[4, :3, 3] + F[5, :3, 3]), atol=TOL)
        for k, z in ((0, -0.008), (1, -0.028)):
            np.testing.assert_allclose(p[k], F[3, :3, 3] + z * F[3, :3, 2], atol=TOL)


def test_points_equal_pinocchio_fk_at_random_configurations(psm: PSM) -> None:
    pm = psm.pinocchio
    worst = 0.0
    for q in random_configs(psm, 200, seed=7, min_insertion=0.0):
        pin.forwardKinematics(pm.model, pm.data, q)
        p = psm.tool_feature_points(q)
        a = psm.tool_feature_axes(q)
        for k, f in enumerate(psm.params.tool_features):
            M = pm.data.oMi[pm.model.getJointId(f.link)]
            worst = max(worst, float(np.abs(M.act(f.centre_m) - p[k]).max()))
            np.testing.assert_allclose(M.rotation @ f.axis, a[k], atol=1e-12)
    assert worst < 1e-12


def test_finite_differences_equal_the_point_jacobian(psm: PSM) -> None:
    """dp/dt along a random joint velocity: central differences of `tool_feature_points` equal the
    geometric point Jacobian (z_i x (p - o_i) for revolute joints before the point's link, z_i for the
    insertion, 0 after the link), and the axes turn with the link's angular velocity."""
    rng = np.random.default_rng(5)
    h = 1e-6
    for q in random_configs(psm, 40, seed=9):
        dq = rng.normal(size=psm.n_joints)
        F = psm.link_frames(q)
        z, o = F[:, :3, 2], F[:, :3, 3]
        p, a = psm.tool_feature_points(q), psm.tool_feature_axes(q)
        dp = (psm.tool_feature_points(q + h * dq) - psm.tool_feature_points(q - h * dq)) / (2 * h)
        da = (psm.tool_feature_axes(q + h * dq) - psm.tool_feature_axes(q - h * dq)) / (2 * h)
        for k, f in enumerate(psm.params.tool_features):
            last = psm.joint_names.index(f.link)
            v = np.zeros(3)
            w = np.zeros(3)
            for i in range(last + 1):
                if i == psm.insertion_index:
                    v += z[i] * dq[i]
                else:
                    v += np.cross(z[i], p[k] - o[i]) * dq[i]
                    w += z[i] * dq[i]
            np.testing.assert_allclose(dp[k], v, atol=1e-8)
            np.testing.assert_allclose(da[k], np.cross(w, a[k]), atol=1e-8)


def test_a_config_without_tool_features_loads_with_none(doc: dict[str, Any]) -> None:
    d = copy.deepcopy(doc)
    del d["tool_features"]
    psm = PSM(params_from_dict(d))
    assert psm.params.tool_features == ()
    assert psm.tool_feature_points(psm.q_home).shape == (0, 3)


def _feature(doc: dict[str, Any], i: int, key: str, value: Any) -> dict[str, Any]:
    d = copy.deepcopy(doc)
    if value is KeyError:
        del d["tool_features"][i][key]
    else:
        d["tool_features"][i][key] = value
    return d


@pytest.mark.parametrize(
    ("i", "key", "value", "key_path", "allowed"),
    [
        (0, "link", "elbow", "tool_features[0].link",
         "one of the joint names ['outer_yaw', 'outer_pitch', 'insertion', 'tool_roll', 'wrist_pitch', "
         "'wrist_yaw']"),
        (1, "axis", [0.0, 0.0, 0.0], "tool_features[1].axis", "a unit 3-vector (its norm is 0)"),
        (2, "axis", [1.0, 1.0, 0.0], "tool_features[2].axis", "a unit 3-vector (its norm is 1.41421)"),
        (2, "axis", [1.0, 0.0], "tool_features[2].axis", "a list of 3 finite numbers"),
        (0, "centre_m", [0.0, "x", 0.0], "tool_features[0].centre_m[1]", "a finite number"),
        (0, "length_m", 0.0, "tool_features[0].length_m", "a number > 0"),
        (1, "diameter_m", -0.001, "tool_features[1].diameter_m", "a number > 0"),
        (2, "diameter_m", KeyError, "tool_features[2].diameter_m", "a value (this key is required)"),
        (0, "colour", "orange", "tool_features[0].colour", "one of the known keys ['name', 'link', 'centre_m', "
         "'axis', 'length_m', 'diameter_m']"),
        (0, "name", "Shaft band", "tool_features[0].name",
         "a lower-case identifier [a-z][a-z0-9_]* (it names a sim geom)"),
    ],
)
def test_bad_feature_names_the_key(doc: dict[str, Any], i: int, key: str, value: Any, key_path: str,
                                   allowed: str | None) -> None:
    with pytest.raises(ConfigError) as info:
        params_from_dict(_feature(doc, i, key, value))
    assert info.value.key_path == key_path
    assert key_path in str(info.value)
    if allowed is not None:
        assert info.value.allowed == allowed
    if key in ("link", "length_m", "diameter_m", "name") and value is not KeyError:
        assert info.value.value == value


def test_duplicate_feature_names_are_refused(doc: dict[str, Any]) -> None:
    d = copy.deepcopy(doc)
    d["tool_features"][1]["name"] = "shaft_distal"
    with pytest.raises(ConfigError) as info:
        params_from_dict(d)
    assert info.value.key_path == "tool_features[].name"
    assert info.value.allowed == "unique feature names"
