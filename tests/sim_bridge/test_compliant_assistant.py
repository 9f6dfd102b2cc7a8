"""The compliant assistant (``grasper.hold: compliant``) and tool collisions (``contact.tool_collisions``).

Measured with `close_off_centre` (the jaws open at 75 deg, approach the wire at 0.4 of the arc 3 mm off centre
along the closing direction, and close): the needle's centre moves
- default weld (today's bench): 2.9 mm, and the jaws centre and capture it (MuJoCo's weld is ~1 kN/m here);
- the stiffest MuJoCo weld (solimp d 0.9999, torquescale 10): 0.8-0.9 mm, one blade stalls on the wire;
- the compliant hand: 3.0-3.2 mm, and the jaws capture it.
A centred close moves it 0.3-0.5 mm in every mode (the closing blades push the wire along the jaws). No weld
on this 0.2 g needle holds it within 0.1 mm against the arm-driven jaws (docs/reality-gap.md).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planner.frames import inverse
from planner.kinematics import PSM
from sim_bridge.config import load_sim_config
from sim_bridge.world import SimWorld
from tests.sim_bridge.helpers import approach_open, grasp_pose_world, scripted_grasp, stream_line

FRACTION = 0.4  # arc fraction from the tip of the scripted grasps (as tests/sim_bridge/test_grasp.py)
OFF_CENTRE = 0.003  # [m] along the jaws' closing direction


def _world(**grasper: object) -> SimWorld:
    cfg = load_sim_config("sim_bench_hard.yaml")
    if grasper:
        cfg = dataclasses.replace(cfg, grasper=dataclasses.replace(cfg.grasper, **grasper))
    return SimWorld(cfg)


@pytest.fixture(scope="module")
def hard():
    w = _world()
    yield w
    w.close()


def close_off_centre(world: SimWorld, offset: float, open_deg: float = 75.0) -> tuple[float, tuple[int, int]]:
    """Approach with the jaws open `open_deg`, `offset` [m] off the wire along the closing direction, close;
    returns how far the needle's centre moved over the close [m] and the blades' contacts."""
    world.reset()
    psm = PSM.default()
    T_rw = inverse(world.ground_truth.T_world_rc())
    T_grasp = grasp_pose_world(world, FRACTION)
    T_grasp[:3, 3] += offset * T_grasp[:3, 1]
    approach_open(world, psm, T_rw, T_grasp, open_deg)
    gt = world.ground_truth
    p0 = gt.T_world_needle()[:3, 3].copy()
    world.arm.jaw.move_jp(math.radians(-20))
    while world.arm.jaw.is_busy():
        world.tick()
    world.run_for(0.2)
    return float(np.linalg.norm(gt.T_world_needle()[:3, 3] - p0)), gt.jaw_needle_contacts()


@pytest.mark.slow  # ~10 s: two worlds
def test_the_compliant_hand_yields_to_an_off_centre_close_where_the_stiffest_weld_does_not(hard):
    moved, (a, b) = close_off_centre(hard, OFF_CENTRE)
    assert moved > 1e-3  # the jaws pushed the needle and hand against the springs ...
    assert a > 0  # ... onto the jaws' centre: both blades hold it
    assert b > 0
    with _world(hold="weld", weld_solimp=(0.9999, 0.9999, 0.001), weld_torquescale=10.0) as stiff:
        moved_stiff, contacts = close_off_centre(stiff, OFF_CENTRE)
    assert moved_stiff < 0.5 * moved  # measured 0.84 mm against 3.2 mm
    assert min(contacts) == 0  # one blade stalled on the wire, the other never reached it


def drag_after_grip(world: SimWorld, drag_ws: np.ndarray, duration: float = 0.17) -> tuple[int, int]:
    """A centred close; on the first tick both blades touch the wire the arm carries on by `drag_ws` [m]
    (world) over `duration` [s] while the hand holds still, as the moving grasp's arm brakes after the grip
    (docs/moving-grasp.md, "The assistant in a hand-off"); then the jaw closes on and settles 0.3 s, the
    hand lets go, 0.5 s. Returns the blades' contacts at the end."""
    world.reset()
    psm = PSM.default()
    T_rw = inverse(world.ground_truth.T_world_rc())
    T_grasp = grasp_pose_world(world, FRACTION)
    q = approach_open(world, psm, T_rw, T_grasp)
    gt = world.ground_truth
    world.arm.jaw.move_jp(math.radians(-20.0))
    while min(gt.jaw_needle_contacts()) == 0 and world.arm.jaw.is_busy():
        world.tick()
    assert min(gt.jaw_needle_contacts()) > 0, "the jaws closed without gripping the wire"
    T_end = T_grasp.copy()
    T_end[:3, 3] += drag_ws
    stream_line(world, psm, T_rw @ T_grasp, T_rw @ T_end, q, duration)
    while world.arm.jaw.is_busy():
        world.tick()
    world.run_for(0.3)
    world.grasper.release(world.clock.now())
    world.run_for(0.5)
    return gt.jaw_needle_contacts()


def test_the_weld_hand_loses_a_needle_the_braking_arm_drags_and_the_compliant_hand_keeps_it():
    """The moving grasp's arm, braking from ~25 mm/s after the grip, carried the gripped needle 1.7-2.8 mm
    from a hand stopped dead (per-tick logs of two lost grasps, docs/moving-grasp.md). Scripted here: 3.5 mm
    along world x in 0.17 s. MuJoCo's weld (~1 kN/m at this needle) squeezes the wire out of the jaws;
    a hand's compliance (300 N/m) goes with the jaws, and both blades keep the wire. Measured: the weld lost
    it at 3.5 and 5 mm along x (1.5 and 2.8 mm held); the compliant hand held 0-5 mm along x, x+y, x+z, -x."""
    drag = np.array([0.0035, 0.0, 0.0])
    cfg = load_sim_config("sim_gap_fast.yaml")
    with SimWorld(cfg) as weld:
        assert weld.cfg.grasper.hold == "weld"
        assert min(drag_after_grip(weld, drag)) == 0  # squeezed out: the needle fell when the hand let go
    with SimWorld(dataclasses.replace(cfg, grasper=dataclasses.replace(cfg.grasper, hold="compliant"))) as hand:
        a, b = drag_after_grip(hand, drag)
    assert a > 0
    assert b > 0


def test_the_compliant_hand_has_the_configured_stiffness(hard):
    """A steady force on the needle displaces it by F / k (the rigid hand-needle weld adds < 0.1 %)."""
    hard.reset()
    d, nb = hard.env.mj.data, hard.env.ids.needle_body
    gt = hard.ground_truth
    p0 = gt.T_world_needle()[:3, 3].copy()
    F = 0.1  # [N]
    d.xfrc_applied[nb, :3] = [F, 0.0, 0.0]
    try:
        hard.run_for(1.0)  # ~5 time constants of the 1 kg hand
        dx = gt.T_world_needle()[0, 3] - p0[0]
    finally:
        d.xfrc_applied[nb] = 0.0
    k = hard.cfg.grasper.compliance.stiffness
    # The force acts at the needle's centre of mass, off the hold point: the hand's rotation adds ~2 %.
    assert F / dx == pytest.approx(k, rel=0.05)


@pytest.mark.slow  # ~8 s
def test_with_compliance_and_collisions_a_centred_grasp_still_holds_through_the_lift(hard):
    hard.reset()
    r = scripted_grasp(hard, FRACTION, lift=0.010, hold=1.0)
    gt = hard.ground_truth
    assert not gt.assistant_holding()
    a, b = gt.jaw_needle_contacts()
    assert a > 0
    assert b > 0
    assert r["drift_max_m"] < 1e-4  # as the weld bench's grasp (tests/sim_bridge/test_grasp.py)
    assert r["needle_rise_m"] == pytest.approx(0.010, abs=5e-4)
    blades = [p.bodies for p in gt.unplanned_contacts().pairs if any("blade" in b for b in p.bodies)]
    assert not blades  # the grasp is planned, not a collision


def test_a_blade_touching_the_needle_with_the_jaws_open_is_unplanned(hard):
    """The jaws open 40 deg, 4.5 mm off centre: a blade's outer face lands on the wire and pushes the needle
    away before the close (measured: 4.0 mm, ~2.8 N, no blade holds it); that bump is logged."""
    moved, contacts = close_off_centre(hard, 0.0045, open_deg=40.0)
    assert moved > 1e-3
    assert contacts == (0, 0)  # knocked out: neither blade holds it
    pairs = [p for p in hard.ground_truth.unplanned_contacts().pairs if any("blade" in b for b in p.bodies)]
    assert pairs, "an outer blade face pushed the needle away, and nothing was logged"
    assert max(p.peak_force_n for p in pairs) > 0.5  # [N]


def test_the_shaft_pushed_into_a_board_is_an_unplanned_contact(hard):
    """Yaw 0.25 rad away from the needle, bend the wrist 75 deg (the jaws sideways) and insert until the wrist
    and shaft end press into the /ws floor: the tip frame reaches z = 1.7 mm at 0.21 m, -7.5 mm at 0.22 m."""
    hard.reset()
    gt = hard.ground_truth
    assert gt.unplanned_contacts().n_events == 0
    q = np.array(hard.arm.measured_js().position)
    for joint, value in ((2, 0.09), (0, 0.25), (4, math.radians(75.0)), (2, 0.19)):  # around the needle
        q[joint] = value
        hard.arm.move_jp(q)
        while hard.arm.is_busy():
            hard.tick()
    assert gt.unplanned_contacts().n_events == 0  # clear of everything above the floor
    q[2] = 0.225
    hard.arm.move_jp(q)
    hard.run_for(0.8)
    pairs = {p.bodies: p for p in gt.unplanned_contacts().pairs}
    tool = [p for k, p in pairs.items() if "ws_floor_backing" in k and any(b.endswith("_link") for b in k)]
    assert tool, f"no tool-board contact: {sorted(pairs)}"
    assert max(p.peak_force_n for p in tool) > 1.0  # [N] the insertion servo pressed it into the board
    assert all(p.first_s > 0.0 and p.events >= 1 for p in tool)


def test_the_tool_collisions_are_off_and_the_proxies_absent_by_default(world):
    m = world.env.mj.model
    names = [m.geom(g).name for g in range(m.ngeom)]
    assert not [n for n in names if n.endswith("_collision")]
    assert world.cfg.contact.tool_collisions is False
    assert world.cfg.grasper.hold == "weld"


def test_the_collision_proxies_are_invisible(hard):
    m = hard.env.mj.model
    proxies = [g for g in range(m.ngeom) if m.geom(g).name.endswith("_collision")]
    assert len(proxies) >= 6  # shaft, clevis, pulley; the assistant's shaft and two jaws
    assert all(m.geom_group[g] == 0 and m.geom_rgba[g, 3] == 0.0 for g in proxies)
    assert all(m.geom_contype[g] != 0 for g in proxies)
