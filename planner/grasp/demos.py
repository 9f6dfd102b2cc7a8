"""Demonstration grasps: the CSV file format, its reader and writer, and a recorder for sim runs.

File format (``configs/grasp_demos_example.csv`` is an example)
----------------------------------------------------------------
A UTF-8 CSV file. Lines whose first character is ``#`` are comments, anywhere. The first other line is
the header; the columns may come in any order, unknown columns are refused (a typo must not pass
silently). One data row per demonstrated grasp: the tool-tip pose at the moment the jaws closed,
*in the needle frame* (``T_needle_tip``; needle frame and tip frame as in `planner.grasp.params`), and the
needle it held.

=====================  ===========================================================================
column                 meaning
=====================  ===========================================================================
``label``              optional free text (trial id, user); may be empty
``radius_m``           needle arc radius to the wire's centre line [m]
``arc_angle_rad``      angle the needle spans, tail end to tip [rad] (pi for a 1/2 circle)
``tail_end_angle_rad`` polar angle of the tail end in the needle frame [rad] (0 if x points at it)
``x_m,y_m,z_m``        tip position in the needle frame [m]
``r00 ... r22``        rotation ``R_needle_tip``, row-major (``r01`` is row 0, column 1)
=====================  ===========================================================================

Rows are numbered from 1 (the header is row 0); every error names the row, the line and the field.
A row is a valid grasp when its rotation is proper (to `ROTATION_TOLERANCE`), the jaws' centre line
passes within `MAX_GRASP_DISTANCE` of the wire, the wire crosses the jaw faces by at most `MAX_TWIST`,
the grasp point lies on the needle (0 <= s <= 1) and the depth is inside the jaws.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.errors import InvalidInput
from planner.frames import transform
from planner.grasp.errors import DemonstrationError
from planner.grasp.params import GraspParams, NeedleGeometry, T_needle_from_rc, grasp_params_from_pose

__all__ = [
    "COLUMNS",
    "Demonstration",
    "DemonstrationRecorder",
    "demonstration_params",
    "read_demonstrations",
    "record_events",
    "write_demonstrations",
]

ROTATION_COLUMNS = tuple(f"r{i}{j}" for i in range(3) for j in range(3))
POSITION_COLUMNS = ("x_m", "y_m", "z_m")
NEEDLE_COLUMNS = ("radius_m", "arc_angle_rad", "tail_end_angle_rad")
COLUMNS = ("label", *NEEDLE_COLUMNS, *POSITION_COLUMNS, *ROTATION_COLUMNS)
REQUIRED = tuple(c for c in COLUMNS if c != "label")  # every column but the label, in file order

# |R^T R - I| and |det R - 1| allowed in a file: a rotation printed with 6 significant digits is off by
# ~1e-6; 1e-4 still rejects a scaled, sheared or transposed-wrong matrix. Accepted rotations are
# re-orthonormalised (nearest rotation, by SVD).
ROTATION_TOLERANCE = 1e-4
# The jaws' mid-line must pass within 1 mm of the wire's centre line: more than twice the radius of the
# 0.8 mm wire (configs/needle.yaml), so a pose farther off cannot have the wire between the jaws.
MAX_GRASP_DISTANCE = 1e-3
# The wire may cross the jaw faces by at most 20 deg: a clamped wire lies in the faces (0 deg); the
# slack covers the needle-normal error of a tracked demonstration (a few degrees) with margin.
MAX_TWIST = math.radians(20.0)

_HEADER_COMMENT = (
    "# needle-pickup grasp demonstrations: tool-tip pose in the needle frame at jaw closure "
    "(format: planner/grasp/demos.py)\n"
)


@dataclass(frozen=True)
class Demonstration:
    """One demonstrated grasp: ``T_needle_tip`` (4x4) [m] and the needle it held.

    `source`, `row` and `line` say where it was read from, for error messages (None when made in memory).
    """

    T_needle_tip: NDArray[np.float64]
    needle: NeedleGeometry
    label: str = ""
    source: str = "<memory>"
    row: int | None = None
    line: int | None = field(default=None, compare=False)

    def error(self, column: str, value: object, reason: str) -> DemonstrationError:
        return DemonstrationError(self.source, self.row, column, value, reason, self.line)


def _nearest_rotation(M: NDArray[np.float64]) -> NDArray[np.float64]:
    U, _, Vt = np.linalg.svd(M)
    R = U @ Vt
    if np.linalg.det(R) < 0.0:
        U[:, -1] *= -1.0
        R = U @ Vt
    return R


# ----------------------------------------------------------------------------------------------- read


def read_demonstrations(path: str | Path) -> tuple[Demonstration, ...]:
    """Read a demonstrations CSV (module docstring). Raises `DemonstrationError` naming row and field."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DemonstrationError(str(p), None, "<file>", str(p), "no such file") from None
    except UnicodeDecodeError as exc:
        raise DemonstrationError(str(p), None, "<file>", str(p), f"not UTF-8 text ({exc.reason})") from None
    return parse_demonstrations(text, source=str(p))


def parse_demonstrations(text: str, source: str = "<memory>") -> tuple[Demonstration, ...]:
    """Parse the text of a demonstrations CSV; `source` names it in errors."""
    kept = [(i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip() and not line.startswith("#")]
    if not kept:
        raise DemonstrationError(source, None, "<header>", "", "empty file: expected a header line with the columns "
                                 f"{', '.join(COLUMNS)}")
    line_numbers = [n for n, _ in kept]
    reader = csv.reader(io.StringIO("\n".join(line for _, line in kept)))
    rows = list(reader)
    header = [h.strip() for h in rows[0]]
    header_line = line_numbers[0]
    seen: set[str] = set()
    for name in header:
        if name not in COLUMNS:
            raise DemonstrationError(source, 0, name, name,
                                     f"unknown column; the known columns are {', '.join(COLUMNS)}", header_line)
        if name in seen:
            raise DemonstrationError(source, 0, name, name, "column given twice", header_line)
        seen.add(name)
    missing = [c for c in COLUMNS if c in REQUIRED and c not in seen]
    if missing:
        raise DemonstrationError(source, 0, missing[0], None,
                                 f"required column missing (missing: {', '.join(missing)})", header_line)

    demos: list[Demonstration] = []
    for k, cells in enumerate(rows[1:], start=1):
        line = line_numbers[k]
        if len(cells) != len(header):
            raise DemonstrationError(source, k, "<row>", ",".join(cells),
                                     f"has {len(cells)} cells, the header has {len(header)}", line)
        values = dict(zip(header, (c.strip() for c in cells), strict=True))
        demos.append(_row(values, source, k, line))
    if not demos:
        raise DemonstrationError(source, None, "<rows>", 0, "no data rows after the header", header_line)
    return tuple(demos)


def _number(values: dict[str, str], name: str, source: str, row: int, line: int) -> float:
    raw = values[name]
    try:
        x = float(raw)
    except ValueError:
        raise DemonstrationError(source, row, name, raw, "not a number", line) from None
    if not math.isfinite(x):
        raise DemonstrationError(source, row, name, raw, "must be finite", line)
    return x


def _row(values: dict[str, str], source: str, row: int, line: int) -> Demonstration:
    num = {name: _number(values, name, source, row, line) for name in REQUIRED}
    try:
        needle = NeedleGeometry(num["radius_m"], num["arc_angle_rad"], num["tail_end_angle_rad"])
    except InvalidInput as exc:
        bad = "radius_m" if "radius" in str(exc) else "arc_angle_rad"
        raise DemonstrationError(source, row, bad, values[bad], str(exc), line) from None
    R = np.array([[num[f"r{i}{j}"] for j in range(3)] for i in range(3)])
    orth = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if orth > ROTATION_TOLERANCE or abs(det - 1.0) > ROTATION_TOLERANCE:
        raise DemonstrationError(source, row, "r00..r22", R.round(6).tolist(),
                                 f"not a proper rotation (|R^T R - I| = {orth:.2e}, det = {det:.6f}; tolerance "
                                 f"{ROTATION_TOLERANCE:g})", line)
    p = np.array([num[c] for c in POSITION_COLUMNS])
    T = transform(_nearest_rotation(R), p)
    T.setflags(write=False)
    return Demonstration(T, needle, values.get("label", ""), source, row, line)


# ----------------------------------------------------------------------------------- rows -> parameters


def demonstration_params(demos: Iterable[Demonstration], jaw_length: float | None = None) -> list[GraspParams]:
    """Read each demonstration as `GraspParams`; a row that is not a grasp of its needle raises
    `DemonstrationError` naming the row and the field (see the module docstring for the rules)."""
    out = []
    for d in demos:
        fit = grasp_params_from_pose(d.T_needle_tip, d.needle)
        pos = ",".join(POSITION_COLUMNS)
        if fit.distance > MAX_GRASP_DISTANCE:
            raise d.error(pos, d.T_needle_tip[:3, 3].tolist(),
                          f"the jaws' mid-line passes {fit.distance * 1e3:.3g} mm from the needle's wire (max "
                          f"{MAX_GRASP_DISTANCE * 1e3:g} mm): not a grasp of this needle")
        if not 0.0 <= fit.params.s <= 1.0:
            end = "tip" if fit.params.s < 0.0 else "tail"
            raise d.error(pos, d.T_needle_tip[:3, 3].tolist(),
                          f"the grasp point lies beyond the needle's {end} (arc fraction from the tip s = "
                          f"{fit.params.s:.3g}, must be in [0, 1])")
        if fit.params.depth <= 0.0 or (jaw_length is not None and fit.params.depth >= jaw_length):
            limit = "inside the jaws" if jaw_length is None else f"in (0, {jaw_length:g}) m"
            raise d.error(pos, d.T_needle_tip[:3, 3].tolist(),
                          f"the wire is at depth {fit.params.depth:.4g} m along the jaws, must be {limit}")
        if fit.twist > MAX_TWIST:
            raise d.error("r00..r22", np.round(d.T_needle_tip[:3, :3], 6).tolist(),
                          f"the wire crosses the jaw faces at {math.degrees(fit.twist):.3g} deg (max "
                          f"{math.degrees(MAX_TWIST):g} deg): the jaws could not clamp it")
        out.append(fit.params)
    return out


# ---------------------------------------------------------------------------------------------- write


def _cells(d: Demonstration) -> list[str]:
    T, n = d.T_needle_tip, d.needle
    vals = {"label": d.label, "radius_m": n.radius, "arc_angle_rad": n.arc_angle,
            "tail_end_angle_rad": n.tail_end_angle, "x_m": T[0, 3], "y_m": T[1, 3], "z_m": T[2, 3]}
    vals.update({f"r{i}{j}": T[i, j] for i in range(3) for j in range(3)})
    return [v if isinstance(v, str) else f"{float(v):.17g}" for v in (vals[c] for c in COLUMNS)]


def write_demonstrations(path: str | Path, demos: Iterable[Demonstration]) -> Path:
    """Write demonstrations as a new CSV file (overwrites `path`)."""
    p = Path(path)
    with p.open("w", encoding="utf-8", newline="") as f:
        f.write(_HEADER_COMMENT)
        w = csv.writer(f, lineterminator="\n")
        w.writerow(COLUMNS)
        for d in demos:
            w.writerow(_cells(d))
    return p


class DemonstrationRecorder:
    """Appends grasp events to a demonstrations CSV as they happen (the simulator calls `record`).

    Each event is the needle pose and the tool-tip pose in ``/rc`` when the jaws closed; the row stores
    ``T_needle_tip = inverse(T_rc_needle) @ T_rc_tip``. The file is created with its header if it is
    missing or empty; otherwise rows are appended (its header must be this module's `COLUMNS`).
    """

    def __init__(self, path: str | Path, needle: NeedleGeometry) -> None:
        self.path = Path(path)
        self.needle = needle
        self._recorded: list[Demonstration] = []
        if self.path.exists() and self.path.stat().st_size > 0:
            header = next((ln for ln in self.path.read_text(encoding="utf-8").splitlines()
                           if ln.strip() and not ln.startswith("#")), "")
            if [h.strip() for h in header.split(",")] != list(COLUMNS):
                raise DemonstrationError(str(self.path), 0, "<header>", header,
                                         f"cannot append: the header must be {','.join(COLUMNS)}")
        else:
            with self.path.open("w", encoding="utf-8", newline="") as f:
                f.write(_HEADER_COMMENT)
                csv.writer(f, lineterminator="\n").writerow(COLUMNS)

    @property
    def recorded(self) -> tuple[Demonstration, ...]:
        """The demonstrations recorded by this recorder so far."""
        return tuple(self._recorded)

    def record(self, T_rc_needle: ArrayLike, T_rc_tip: ArrayLike, label: str = "",
               needle: NeedleGeometry | None = None) -> Demonstration:
        """Append one grasp event; returns the `Demonstration` written."""
        T = T_needle_from_rc(T_rc_needle, T_rc_tip)
        T.setflags(write=False)
        if "\n" in label or "\r" in label:
            raise InvalidInput(f"label {label!r} must be one line")
        demo = Demonstration(T, needle or self.needle, label, str(self.path))
        with self.path.open("a", encoding="utf-8", newline="") as f:
            csv.writer(f, lineterminator="\n").writerow(_cells(demo))
        self._recorded.append(demo)
        return demo


def record_events(path: str | Path, events: Sequence[tuple[ArrayLike, ArrayLike]], needle: NeedleGeometry,
                  labels: Sequence[str] | None = None) -> tuple[Demonstration, ...]:
    """Write a sequence of ``(T_rc_needle, T_rc_tip)`` grasp events to a new demonstrations CSV."""
    if labels is not None and len(labels) != len(events):
        raise InvalidInput(f"{len(labels)} labels for {len(events)} events")
    p = Path(path)
    if p.exists():
        p.unlink()
    rec = DemonstrationRecorder(p, needle)
    for k, (T_rc_needle, T_rc_tip) in enumerate(events):
        rec.record(T_rc_needle, T_rc_tip, labels[k] if labels is not None else "")
    return rec.recorded
