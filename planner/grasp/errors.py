"""Errors of the grasp planner: no feasible grasp on the needle, and a bad demonstrations file.

Both subclass the planner's root errors (`planner.errors`), so a caller that catches `Unreachable` or
`InvalidInput` also catches these.
"""

from __future__ import annotations

from collections.abc import Mapping

from planner.errors import InvalidInput, Unreachable


class GraspUnreachable(Unreachable):
    """No grasp of the needle is feasible: every candidate breaks a joint limit or an RCM rule.

    The servo should wait for the assistant to move the needle. The message names the limit that blocks
    most candidates, so the log says *why* (e.g. the needle is too close to the RCM, or faces away).

    Attributes:
        blocking: the limit named most often over the candidates, e.g. ``"joint insertion upper"`` (the
            needle is too far), ``"joint wrist_pitch lower"`` or ``"rcm min_insertion"`` (too close).
        counts: how many candidates each limit blocked (a candidate may break several), most common first.
        n_candidates: how many candidate grasps were tried.
        blocks_every_candidate: the limits broken by *every* candidate (empty if none is universal).
    """

    def __init__(self, counts: Mapping[str, int], n_candidates: int, blocks_every_candidate: tuple[str, ...],
                 detail: str = "") -> None:
        ordered = dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
        self.counts = ordered
        self.n_candidates = n_candidates
        self.blocks_every_candidate = blocks_every_candidate
        self.blocking = next(iter(ordered), "unknown")
        listing = ", ".join(f"{k} ({v})" for k, v in list(ordered.items())[:4]) or "none recorded"
        every = (f"; broken by every candidate: {', '.join(blocks_every_candidate)}"
                 if blocks_every_candidate else "")
        extra = f" ({detail})" if detail else ""
        super().__init__(
            f"no feasible grasp on the needle: all {n_candidates} candidate grasps are blocked, most often by "
            f"{self.blocking}{every}; counts: {listing}{extra}"
        )


class DemonstrationError(InvalidInput):
    """A demonstrations file (or one of its rows) is malformed or not a grasp of the needle.

    Attributes:
        source: the file (or ``"<memory>"``).
        row: the 1-based data row (the header is row 0), or ``None`` for a file-level problem.
        field: the offending column(s), e.g. ``"r01"`` or ``"x_m,y_m,z_m"``.
        value: the offending value as read.
        reason: what is wrong and what is allowed.
        line: the 1-based line of the file, when read from one (comments and the header count).
    """

    def __init__(self, source: str, row: int | None, field: str, value: object, reason: str,
                 line: int | None = None) -> None:
        self.source = source
        self.row = row
        self.field = field
        self.value = value
        self.reason = reason
        self.line = line
        where = source if row is None else f"{source}, row {row}"
        if line is not None:
            where += f" (line {line})"
        super().__init__(f"{where}, field {field!r} = {value!r}: {reason}")
