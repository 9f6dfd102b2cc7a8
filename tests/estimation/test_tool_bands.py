"""The visible-band model (estimation/tool_bands.py) against a ray-cast rendering of the band: its side, and
the end face a 0.1 mm sleeve shows beside the part it is painted on (tests/estimation/tool_scene.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation.errors import InvalidInput
from estimation.tool_bands import SLEEVE_RIM_M, ToolBands, band_images
from tests.estimation.tool_scene import band_coverage

CENTRE = np.array([0.01, -0.005, 0.12])  # [m] in ee


def _axis(angle_deg: float, sign: float = 1.0) -> np.ndarray:
    a = math.radians(angle_deg)  # angle between the band's axis and the optical axis
    return sign * np.array([math.sin(a), 0.3 * math.cos(a), -math.cos(a)])


def _ray_cast(rig, camera: int, axis: np.ndarray, bands: ToolBands) -> tuple[np.ndarray, float]:
    """Centroid [px] and area [px^2] of the band's ray-cast coverage (10 x 10 rays per pixel)."""
    cover = band_coverage(rig, camera, CENTRE[None], axis[None], bands, supersample=10)[0][0]
    v, u = np.mgrid[: cover.shape[0], : cover.shape[1]]
    return np.array([(cover * u).sum(), (cover * v).sum()]) / cover.sum(), float(cover.sum())


def _projected_centre(rig, camera: int) -> np.ndarray:
    c = CENTRE if camera == 0 else rig.T_er_ee[:3, :3] @ CENTRE + rig.T_er_ee[:3, 3]
    K = (rig.left, rig.right)[camera].K
    return np.array([K[0, 0] * c[0] / c[2] + K[0, 2], K[1, 1] * c[1] / c[2] + K[1, 2]])


@pytest.mark.parametrize("angle_deg", [90.0, 60.0, 30.0, 10.0])
@pytest.mark.parametrize("diameter", [0.0086, 0.0042])
@pytest.mark.parametrize("rim", [SLEEVE_RIM_M, 0.0])
def test_centroid_and_area_match_the_ray_cast_band(rig, angle_deg: float, diameter: float, rim: float) -> None:
    axis = _axis(angle_deg)
    bands = ToolBands(np.array([0.003]), np.array([diameter]), rim)
    model = band_images(rig, CENTRE[None], axis[None], bands)
    for ci in range(2):
        centroid, area = _ray_cast(rig, ci, axis, bands)
        assert np.abs(_projected_centre(rig, ci) + model.offset_px[ci, 0] - centroid).max() < 0.05
        assert model.area_px[ci, 0] == pytest.approx(area, rel=0.005)
        assert model.visible[ci, 0]
    if angle_deg <= 60.0:  # seen obliquely the offset is large: the reason for the model
        bulge_px = math.pi / 4 * 800 * diameter / 2 * math.cos(math.radians(angle_deg)) / 0.12
        assert np.linalg.norm(model.offset_px[0, 0]) > 0.5 * bulge_px


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_sleeve_end_face_moves_the_centroid(rig, sign: float) -> None:
    """The design's 0.1 mm sleeve shows its camera-side end face, ~5 % of the band's image at its end: the
    centroid moves by 0.4-0.6 px (what the model missed on MuJoCo's renders before it modelled the face);
    whichever way the axis points (the camera-side face is the one that counts)."""
    axis = _axis(45.0, sign)
    sleeve = ToolBands(np.array([0.003]), np.array([0.0086]))
    flush = ToolBands(np.array([0.003]), np.array([0.0086]), 0.0)
    assert sleeve.rim_m[0] == SLEEVE_RIM_M == pytest.approx(0.5 * (0.0086 - 0.0084))
    with_face, without = (band_images(rig, CENTRE[None], axis[None], b) for b in (sleeve, flush))
    centroid, area = _ray_cast(rig, 0, axis, sleeve)
    shift = np.linalg.norm(with_face.offset_px[0, 0] - without.offset_px[0, 0])
    assert 0.3 < shift < 1.0
    assert np.abs(_projected_centre(rig, 0) + with_face.offset_px[0, 0] - centroid).max() < 0.05
    assert np.abs(_projected_centre(rig, 0) + without.offset_px[0, 0] - centroid).max() > 0.3
    assert 1.02 < with_face.area_px[0, 0] / without.area_px[0, 0] < 1.1
    assert with_face.area_px[0, 0] == pytest.approx(area, rel=0.005)


def test_behind_the_camera_is_not_visible_and_bad_input_is_refused(rig) -> None:
    bands = ToolBands(np.array([0.003, 0.003]), np.array([0.0086, 0.0042]))
    centres = np.array([[0.0, 0.0, 0.12], [0.0, 0.0, -0.05]])
    axes = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    img = band_images(rig, centres, axes, bands)
    assert img.visible[:, 0].all()
    assert not img.visible[:, 1].any()
    assert (img.area_px[:, 1] == 0.0).all()
    with pytest.raises(InvalidInput, match="nonzero"):
        band_images(rig, centres, np.zeros((2, 3)), bands)
    with pytest.raises(InvalidInput, match="same features"):
        band_images(rig, centres[:1], axes[:1], bands)
    with pytest.raises(InvalidInput, match="band sizes must be > 0"):
        ToolBands(np.array([0.003]), np.array([0.0]))
    with pytest.raises(InvalidInput, match="two"):
        ToolBands(np.array([0.003, 0.003]), np.array([0.004]))
    with pytest.raises(InvalidInput, match="rim_m"):
        ToolBands(np.array([0.003]), np.array([0.004]), -1e-4)
    with pytest.raises(InvalidInput, match="rim_m"):
        ToolBands(np.array([0.003]), np.array([0.004]), 0.002)
    with pytest.raises(InvalidInput, match="rim_m"):
        ToolBands(np.array([0.003, 0.003]), np.array([0.004, 0.004]), np.array([1e-4, 1e-4, 1e-4]))
    per_band = ToolBands(np.array([0.003, 0.003]), np.array([0.0086, 0.0042]), np.array([1e-4, 0.0]))
    assert per_band.rim_m.tolist() == [1e-4, 0.0]
