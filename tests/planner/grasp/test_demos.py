"""Demonstration files: round trips through the recorder, and bad files that name the row and the field."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planner.errors import InvalidInput
from planner.frames import inverse
from planner.grasp.demos import (
    COLUMNS,
    Demonstration,
    DemonstrationRecorder,
    demonstration_params,
    read_demonstrations,
    record_events,
    write_demonstrations,
)
from planner.grasp.errors import DemonstrationError
from planner.grasp.params import GraspParams, NeedleGeometry, T_needle_tip
from planner.grasp.prior import fit_prior
from planner.psm_params import CONFIG_DIR

NEEDLE = NeedleGeometry(0.012, math.pi, -math.radians(20.0))
GOOD = GraspParams(0.65, 0.1, 0.02, 0.006, False)


def _row_cells(T: np.ndarray, needle: NeedleGeometry = NEEDLE, label: str = "ok") -> dict[str, str]:
    vals = {"label": label, "radius_m": needle.radius, "arc_angle_rad": needle.arc_angle,
            "tail_end_angle_rad": needle.tail_end_angle, "x_m": T[0, 3], "y_m": T[1, 3], "z_m": T[2, 3]}
    vals.update({f"r{i}{j}": T[i, j] for i in range(3) for j in range(3)})
    return {k: v if isinstance(v, str) else repr(float(v)) for k, v in vals.items()}


def _write(path: Path, rows: list[dict[str, str]], header: list[str] | None = None, comment: bool = True) -> Path:
    header = header or list(COLUMNS)
    lines = ["# a comment line, skipped"] if comment else []
    lines.append(",".join(header))
    lines += [",".join(r.get(h, "") for h in header) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _good_rows(n: int = 3) -> list[dict[str, str]]:
    return [_row_cells(T_needle_tip(GraspParams(0.6 + 0.02 * k, 0.1, 0.0, 0.006), NEEDLE), label=f"r{k}")
            for k in range(n)]


def test_write_read_round_trip_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    demos = []
    for k in range(5):
        g = GraspParams(rng.uniform(0.3, 0.8), rng.uniform(-1, 1), rng.uniform(-0.1, 0.1), 0.005, bool(k % 2))
        demos.append(Demonstration(T_needle_tip(g, NEEDLE), NEEDLE, f"trial {k}"))
    back = read_demonstrations(write_demonstrations(tmp_path / "d.csv", demos))
    assert [d.label for d in back] == [d.label for d in demos]
    assert [d.row for d in back] == [1, 2, 3, 4, 5]
    for a, b in zip(demos, back, strict=True):
        np.testing.assert_allclose(b.T_needle_tip, a.T_needle_tip, atol=1e-16)
        assert b.needle == a.needle


def test_recorder_writes_grasp_events_in_the_needle_frame(tmp_path: Path) -> None:
    """(T_rc_needle, T_rc_tip) events -> rows of T_needle_tip that read back as the grasps made."""
    rng = np.random.default_rng(1)
    events, truth = [], []
    for _ in range(4):
        g = GraspParams(rng.uniform(0.4, 0.8), rng.uniform(-1, 1), 0.0, 0.006, bool(rng.integers(2)))
        T_rc_needle = np.eye(4)
        T_rc_needle[:3, 3] = rng.uniform(-0.02, 0.02, 3) + np.array([0.0, 0.0, -0.15])
        a = rng.uniform(-3, 3)
        c, s = math.cos(a), math.sin(a)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        T_rc_needle[:3, :3] = Rz @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        events.append((T_rc_needle, T_rc_needle @ T_needle_tip(g, NEEDLE)))
        truth.append(g)
    path = tmp_path / "events.csv"
    record_events(path, events, NEEDLE, labels=["a", "b", "c", "d"])
    rec = DemonstrationRecorder(path, NEEDLE)  # appends to the existing file
    rec.record(*events[0], label="again")
    demos = read_demonstrations(path)
    assert [d.label for d in demos] == ["a", "b", "c", "d", "again"]
    for g, p in zip([*truth, truth[0]], demonstration_params(demos), strict=True):
        np.testing.assert_allclose(p.as_vector(), g.as_vector(), atol=1e-12)
        assert p.flip == g.flip
    assert np.allclose(inverse(events[0][0]) @ events[0][1], demos[0].T_needle_tip, atol=1e-15)


def test_the_example_file_loads_and_fits() -> None:
    demos = read_demonstrations(CONFIG_DIR / "grasp_demos_example.csv")
    assert len(demos) >= 5
    prior = fit_prior(CONFIG_DIR / "grasp_demos_example.csv")
    assert 0.5 < prior.s_mean < 0.8  # drawn from the default prior, mode 2/3


# ------------------------------------------------------------------------------------------- bad files

T_GOOD = T_needle_tip(GOOD, NEEDLE)


def _bad_rotation() -> dict[str, str]:
    cells = _row_cells(T_GOOD)
    cells["r00"] = repr(2.0 * float(cells["r00"]))
    return cells


def _far_from_needle() -> dict[str, str]:
    T = T_GOOD.copy()
    T[:3, 3] += 0.003 * T[:3, 1]  # 3 mm beside the wire
    return _row_cells(T)


def _twisted() -> dict[str, str]:
    T = T_GOOD.copy()
    c, s = math.cos(0.6), math.sin(0.6)
    T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return _row_cells(T)


BAD_ROWS = [
    # (row 2's cells, the field the error must name, words in the reason)
    (lambda: {**_row_cells(T_GOOD), "y_m": "abc"}, "y_m", "not a number"),
    (lambda: {**_row_cells(T_GOOD), "r12": "nan"}, "r12", "finite"),
    (lambda: {**_row_cells(T_GOOD), "radius_m": "-0.012"}, "radius_m", "radius"),
    (lambda: {**_row_cells(T_GOOD), "arc_angle_rad": ""}, "arc_angle_rad", "not a number"),
    (_bad_rotation, "r00..r22", "proper rotation"),
    (_far_from_needle, "x_m,y_m,z_m", "from the needle"),
    (lambda: _row_cells(T_needle_tip(GraspParams(-0.2, 0.1, 0.0, 0.006), NEEDLE)), "x_m,y_m,z_m",
     "beyond the needle's tip"),
    (lambda: _row_cells(T_needle_tip(GraspParams(0.6, 0.1, 0.0, -0.002), NEEDLE)), "x_m,y_m,z_m", "depth"),
    (_twisted, "r00..r22", "crosses the jaw faces"),
]


@pytest.mark.parametrize(("make", "field", "words"), BAD_ROWS)
def test_bad_row_names_row_and_field(tmp_path: Path, make, field: str, words: str) -> None:
    rows = _good_rows(3)
    rows[1] = make()  # data row 2, line 4 (a comment line and the header come first)
    path = _write(tmp_path / "bad.csv", rows)
    with pytest.raises(DemonstrationError) as info:
        fit_prior(path, jaw_length=0.010)
    e = info.value
    assert (e.row, e.field, e.line) == (2, field, 4)
    assert words in e.reason
    assert "row 2" in str(e)
    assert repr(field) in str(e)
    assert str(path) in str(e)


def test_bad_header_and_shape(tmp_path: Path) -> None:
    header = list(COLUMNS)
    with pytest.raises(DemonstrationError) as info:
        read_demonstrations(_write(tmp_path / "a.csv", _good_rows(), [h for h in header if h != "r21"]))
    assert (info.value.row, info.value.field) == (0, "r21")
    with pytest.raises(DemonstrationError) as info:
        read_demonstrations(_write(tmp_path / "b.csv", _good_rows(), [*header, "x_mm"]))
    assert info.value.field == "x_mm"
    assert "unknown column" in info.value.reason
    path = tmp_path / "c.csv"
    _write(path, _good_rows())
    path.write_text(path.read_text() + "only,three,cells\n")
    with pytest.raises(DemonstrationError) as info:
        read_demonstrations(path)
    assert info.value.row == 4
    assert "cells" in info.value.reason
    with pytest.raises(DemonstrationError, match="no data rows"):
        read_demonstrations(_write(tmp_path / "d.csv", []))
    (tmp_path / "e.csv").write_text("# only a comment\n")
    with pytest.raises(DemonstrationError, match="empty file"):
        read_demonstrations(tmp_path / "e.csv")
    with pytest.raises(DemonstrationError, match="no such file"):
        read_demonstrations(tmp_path / "missing.csv")


def test_recorder_refuses_a_foreign_file(tmp_path: Path) -> None:
    path = tmp_path / "other.csv"
    path.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(DemonstrationError, match="cannot append"):
        DemonstrationRecorder(path, NEEDLE)
    with pytest.raises(InvalidInput, match="labels"):
        record_events(tmp_path / "x.csv", [(np.eye(4), T_GOOD)], NEEDLE, labels=["a", "b"])
