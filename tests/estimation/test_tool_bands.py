"""The visible-band model (estimation/tool_bands.py) against a ray-cast rendering of the band."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimation.errors import InvalidInput
from estimation.tool_bands import ToolBands, band_images
from tests.estimation.tool_scene import GREY_BGR, ORANGE_BGR, render_bands


def _rendered_centroid(image: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid [px] and area [px^2] of the orange coverage of a ray-cast image (coverage-weighted)."""
    grey, orange = np.array(GREY_BGR, float), np.array(ORANGE_BGR, float)
    cover = (image[..., 2].astype(float) - grey[2]) / (orange[2] - grey[2])  # the red channel is linear in it
    v, u = np.mgrid[: image.shape[0], : image.shape[1]]
    return np.array([(cover * u).sum(), (cover * v).sum()]) / cover.sum(), float(cover.sum())


@pytest.mark.parametrize("angle_deg", [90.0, 60.0, 30.0, 10.0])
@pytest.mark.parametrize("diameter", [0.0086, 0.0042])
def test_centroid_and_area_match_the_ray_cast_band(rig, angle_deg: float, diameter: float) -> None:
    a = math.radians(angle_deg)  # angle between the band's axis and the optical axis
    axis = np.array([math.sin(a), 0.3 * math.cos(a), -math.cos(a)])
    centre = np.array([0.01, -0.005, 0.12])
    bands = ToolBands(np.array([0.003]), np.array([diameter]))
    model = band_images(rig, centre[None], axis[None], bands)
    for ci in range(2):
        centroid, area = _rendered_centroid(render_bands(rig, ci, centre[None], axis[None], bands, supersample=6))
        c_cam = centre if ci == 0 else rig.T_er_ee[:3, :3] @ centre + rig.T_er_ee[:3, 3]
        K = (rig.left, rig.right)[ci].K
        projected = np.array([K[0, 0] * c_cam[0] / c_cam[2] + K[0, 2], K[1, 1] * c_cam[1] / c_cam[2] + K[1, 2]])
        assert np.abs(projected + model.offset_px[ci, 0] - centroid).max() < 0.1
        assert model.area_px[ci, 0] == pytest.approx(area, rel=0.01)
        assert model.visible[ci, 0]
    if angle_deg <= 60.0:  # seen obliquely the offset is large: the reason for the model
        assert np.linalg.norm(model.offset_px[0, 0]) > 0.5 * math.pi / 4 * 800 * diameter / 2 * math.cos(a) / 0.12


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
