"""sim_bridge parts take narrow handles, never the world: no module but world.py imports sim_bridge.world,
at any level (TYPE_CHECKING blocks and function bodies included); and the handles behave as the world's
time and kinematics did."""

from __future__ import annotations

import ast
from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim_bridge.handles import KinematicsSync, MjHandles, TickCounter

SIM_BRIDGE = Path(__file__).resolve().parents[2] / "sim_bridge"
WORLD = "sim_bridge.world"


def _imported_modules(path: Path) -> set[str]:
    """Every module `path` imports anywhere in its AST, relative imports resolved inside sim_bridge."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = "sim_bridge" + (f".{base}" if base else "")
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)  # `from sim_bridge import world`
    return names


def test_the_import_check_sees_every_form_of_import(tmp_path):
    forms = ["import sim_bridge.world", "from sim_bridge.world import SimWorld", "from sim_bridge import world",
             "from .world import SimWorld", "from . import world",
             "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from sim_bridge.world import SimWorld",
             "def f():\n    from sim_bridge.world import SimWorld"]
    for k, src in enumerate(forms):
        p = tmp_path / f"m{k}.py"
        p.write_text(src + "\n")
        assert WORLD in _imported_modules(p), src
    ok = tmp_path / "ok.py"
    ok.write_text("from sim_bridge.world_model import X\nfrom sim_bridge.handles import MjHandles\n")
    assert WORLD not in _imported_modules(ok)


def test_no_sim_bridge_module_but_world_imports_the_world():
    modules = sorted(SIM_BRIDGE.rglob("*.py"))
    assert len(modules) > 15  # the package was found
    offenders = [p.name for p in modules if p.name != "world.py" and WORLD in _imported_modules(p)]
    assert offenders == []


@pytest.fixture
def ball() -> MjHandles:
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body name='ball'><freejoint/><geom size='0.01'/></body></worldbody></mujoco>")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return MjHandles(model, data)


def test_tick_counter_time_is_whole_ticks_times_the_period():
    clock = TickCounter(0.002)
    for _ in range(1000):
        clock.advance()
    assert clock.tick_index == 1000
    assert clock.now() == 1000 * 0.002  # a product, not a running sum
    clock.reset()
    assert (clock.tick_index, clock.now()) == (0, 0.0)


def test_kinematics_refresh_once_per_tick_and_not_after_mark_synced(ball):
    clock = TickCounter(0.002)
    sync = KinematicsSync(ball, clock)
    body = ball.model.body("ball").id
    ball.data.qpos[:3] = [0.1, 0.2, 0.3]
    sync.sync()  # same tick as construction: poses are taken as current
    np.testing.assert_array_equal(ball.data.xpos[body], [0.0, 0.0, 0.0])
    clock.advance()
    sync.sync()
    np.testing.assert_array_equal(ball.data.xpos[body], [0.1, 0.2, 0.3])
    ball.data.qpos[:3] = [0.4, 0.5, 0.6]
    sync.sync()  # already refreshed this tick
    np.testing.assert_array_equal(ball.data.xpos[body], [0.1, 0.2, 0.3])
    clock.advance()
    sync.mark_synced()
    sync.sync()
    np.testing.assert_array_equal(ball.data.xpos[body], [0.1, 0.2, 0.3])
    clock.advance()
    sync.sync()
    np.testing.assert_array_equal(ball.data.xpos[body], [0.4, 0.5, 0.6])
