"""The needle's bands can be left unpainted (``needle.markers.painted: false``) for the markerless estimator."""

from __future__ import annotations

import dataclasses

from sim_bridge.config import SimConfig, load_sim_config
from sim_bridge.needle import MARKER_GEOMS, NeedleGeometry, needle_body
from sim_bridge.rendering import VISIBLE_GEOM_GROUPS


def unpainted(cfg: SimConfig) -> SimConfig:
    return dataclasses.replace(cfg, needle=dataclasses.replace(
        cfg.needle, markers=dataclasses.replace(cfg.needle.markers, painted=False)))


def _bands(cfg: SimConfig) -> dict[str, dict[str, str]]:
    body = needle_body(cfg.needle, cfg.contact, NeedleGeometry.from_config(cfg.needle))
    return {g.get("name", ""): dict(g.attrib) for g in body.iter("geom") if g.get("name") in MARKER_GEOMS}


def test_bands_are_painted_by_default_and_hidden_when_not() -> None:
    cfg = load_sim_config("sim_default.yaml")
    assert cfg.needle.markers.painted
    painted, plain = _bands(cfg), _bands(unpainted(cfg))
    assert set(painted) == set(plain) == set(MARKER_GEOMS)  # the names stay (occlusion fault, segmentation)
    for name in MARKER_GEOMS:
        assert VISIBLE_GEOM_GROUPS[int(painted[name]["group"])] == 1
        assert painted[name]["material"] == "needle_marker"
        assert VISIBLE_GEOM_GROUPS[int(plain[name]["group"])] == 0
        assert "material" not in plain[name]
        assert plain[name]["fromto"] == painted[name]["fromto"]
