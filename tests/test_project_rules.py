"""Project-wide rules that code review alone would miss: import directions, headless OpenCV."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("planner", "servo", "estimation", "sim_bridge", "experiments")
SIMULATOR = ("mujoco", "robosuite")

# docs/architecture.md: which project packages each package may import.
ALLOWED = {
    "experiments": {"servo", "planner", "estimation", "sim_bridge"},
    "servo": {"planner", "estimation"},
    "sim_bridge": {"planner"},
    "estimation": {"planner"},
    "planner": set(),
}
# Where a package may use only part of another: estimation takes planner's pure maths and the shared error
# and config-schema roots, never kinematics or grasping; servo takes estimation's state types only.
ONLY_MODULES = {
    ("estimation", "planner"): {"planner.errors", "planner.frames", "planner.schema"},
    ("servo", "estimation"): {"estimation.state"},
}


def _modules(path: Path) -> set[str]:
    """Every absolute module name `path` imports (``from a.b import c`` gives ``a.b``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.update(f"{node.module}.{a.name}" for a in node.names)  # `from a import b` may name module a.b
    return names


def _within(name: str, allowed: set[str]) -> bool:
    """`name` is an allowed module or something inside one (``planner.frames.transform``)."""
    parts = name.split(".")
    return any(".".join(parts[:k]) in allowed for k in range(1, len(parts) + 1))


def _imports(path: Path) -> set[str]:
    return {name.split(".")[0] for name in _modules(path)}


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_point_one_way(package: str) -> None:
    for path in (REPO / package).rglob("*.py"):
        used = _imports(path)
        forbidden = (used & set(PACKAGES)) - ALLOWED[package] - {package}
        assert not forbidden, f"{path.relative_to(REPO)} imports {sorted(forbidden)}"
        for (user, used_pkg), allowed in ONLY_MODULES.items():
            if package == user:
                extra = {m for m in _modules(path) if m.split(".")[0] == used_pkg and not _within(m, allowed)}
                assert not extra, f"{path.relative_to(REPO)} imports {sorted(extra)}; allowed: {sorted(allowed)}"
        if package in ("planner", "estimation", "servo"):
            sim = used & set(SIMULATOR)
            assert not sim, f"{path.relative_to(REPO)} imports the simulator: {sorted(sim)}"


def test_opencv_is_the_headless_build() -> None:
    """robosuite pulls the GUI `opencv-python`, which shares `cv2`; the setup must leave headless."""
    import cv2

    gui = [line for line in cv2.getBuildInformation().splitlines() if line.strip().startswith("GUI:")]
    assert gui, "no GUI line in cv2 build information"
    assert gui[0].split(":", 1)[1].strip() == "NONE", gui[0]
