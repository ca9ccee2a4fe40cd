"""How two move lists differ: moves added, removed, or moved by more than a tolerance.

Pure: :func:`diff_movelists` takes two :class:`~smartweldd.movelist.MoveList` values and returns a
:class:`MoveListDiff`, whose :meth:`~MoveListDiff.render` is the text ``smartweldd replay`` prints.

Moves are aligned by an edit-distance alignment (insert / delete / substitute), not index by index, so one
extra MoveL early in the program shows as one added move instead of every later move "changed". A substitution
is only allowed between moves of the same workpiece whose targets are within ``pair_gate_mm`` of each other;
farther apart they are reported as one removed and one added move, which is what a person would call them.

A move counts as changed when its target or via point moved by more than ``tol_mm``, turned by more than
``tol_deg``, or its kind, role, workpiece or confdata changed. The header (speed, direction, home) is compared
too: a different weld speed changes the weld as much as a moved target does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from smartweldd.movelist import Move, MoveList, RobTarget

ChangeKind = Literal["added", "removed", "changed"]


@dataclass(frozen=True)
class MoveChange:
    """One difference between the old and the new program.

    ``old_index``/``new_index`` are 0-based move indices (None for the side the move is missing from);
    ``details`` are short human-readable reasons ("target moved 0.42 mm", "kind MoveL -> MoveC").
    """

    change: ChangeKind
    old_index: int | None
    new_index: int | None
    move: Move
    details: tuple[str, ...] = ()
    moved_mm: float = 0.0
    turned_deg: float = 0.0

    def __str__(self) -> str:
        m = self.move
        what = f"{m.kind} {m.role} workpiece {m.workpiece}"
        if self.change == "added":
            return f"+ new move {self.new_index}: {what} to {_fmt_pos(m.target)}"
        if self.change == "removed":
            return f"- old move {self.old_index}: {what} to {_fmt_pos(m.target)}"
        where = f"move {self.old_index}" if self.old_index == self.new_index else \
            f"move {self.old_index} -> {self.new_index}"
        return f"~ {where}: {what}: {'; '.join(self.details)}"


@dataclass(frozen=True)
class MoveListDiff:
    """The result of :func:`diff_movelists`. ``equal`` is True when nothing differs beyond the tolerances."""

    old_count: int
    new_count: int
    changes: tuple[MoveChange, ...]
    header: tuple[str, ...] = ()
    tol_mm: float = 0.1
    tol_deg: float = 0.1
    #: largest target/via displacement (mm) and rotation (deg) over all aligned pairs, changed or not
    max_moved_mm: float = 0.0
    max_turned_deg: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def equal(self) -> bool:
        return not self.changes and not self.header

    def render(self, *, limit: int = 40) -> str:
        """A readable report: one summary line, header differences, then one line per changed move."""
        lines = []
        if self.equal:
            lines.append(f"move lists are equal: {self.old_count} moves, largest difference "
                         f"{self.max_moved_mm:.4f} mm / {self.max_turned_deg:.4f} deg "
                         f"(tolerance {self.tol_mm} mm / {self.tol_deg} deg)")
            return "\n".join(lines)
        c = self.counts
        lines.append(f"move lists differ: {self.old_count} -> {self.new_count} moves; "
                     f"{c.get('added', 0)} added, {c.get('removed', 0)} removed, "
                     f"{c.get('changed', 0)} changed (tolerance {self.tol_mm} mm / {self.tol_deg} deg)")
        lines.extend(f"  {h}" for h in self.header)
        for ch in self.changes[:limit]:
            lines.append(f"  {ch}")
        if len(self.changes) > limit:
            lines.append(f"  ... and {len(self.changes) - limit} more")
        return "\n".join(lines)


def _fmt_pos(t: RobTarget) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in t.pos_mm) + "]"


def _target_delta(a: RobTarget, b: RobTarget) -> tuple[float, float]:
    d_mm = math.dist(a.pos_mm, b.pos_mm)
    # same formula as kinematics.angle_between_quats_deg (q and -q are equal), in plain floats because the
    # alignment calls this for every pair of moves
    dot = abs(sum(x * y for x, y in zip(a.quat_wxyz, b.quat_wxyz, strict=True)))
    return d_mm, math.degrees(2.0 * math.acos(min(1.0, dot)))


def compare_moves(old: Move, new: Move, tol_mm: float, tol_deg: float) -> tuple[list[str], float, float]:
    """Why two aligned moves differ (empty when equal within tolerance), plus their largest mm/deg deltas."""
    details: list[str] = []
    if old.kind != new.kind:
        details.append(f"kind {old.kind} -> {new.kind}")
    if old.role != new.role:
        details.append(f"role {old.role} -> {new.role}")
    if old.workpiece != new.workpiece:
        details.append(f"workpiece {old.workpiece} -> {new.workpiece}")
    moved, turned = _target_delta(old.target, new.target)
    if moved > tol_mm:
        details.append(f"target moved {moved:.3f} mm {_fmt_pos(old.target)} -> {_fmt_pos(new.target)}")
    if turned > tol_deg:
        details.append(f"target turned {turned:.3f} deg")
    if tuple(old.target.conf) != tuple(new.target.conf):
        details.append(f"conf {list(old.target.conf)} -> {list(new.target.conf)}")
    if old.via is not None and new.via is not None:
        vm, vt = _target_delta(old.via, new.via)
        moved, turned = max(moved, vm), max(turned, vt)
        if vm > tol_mm:
            details.append(f"via moved {vm:.3f} mm")
        if vt > tol_deg:
            details.append(f"via turned {vt:.3f} deg")
    elif (old.via is None) != (new.via is None) and old.kind == new.kind:
        details.append("via point " + ("added" if old.via is None else "removed"))
    return details, moved, turned


def _sub_cost(old: Move, new: Move, tol_mm: float, tol_deg: float, gate_mm: float) -> float:
    """0 for equal moves, (0.2, 1.5) for a plausible "changed" pair, inf when they are different moves."""
    if old.workpiece != new.workpiece:
        return math.inf
    d = math.dist(old.target.pos_mm, new.target.pos_mm)
    if d > gate_mm:
        return math.inf
    details, _, _ = compare_moves(old, new, tol_mm, tol_deg)
    if not details:
        return 0.0
    cost = 0.2 + 0.8 * d / gate_mm
    if old.kind != new.kind or old.role != new.role:
        cost += 0.5
    return cost


def _align(old: tuple[Move, ...], new: tuple[Move, ...], tol_mm: float, tol_deg: float,
           gate_mm: float) -> list[tuple[int | None, int | None]]:
    """Minimum-cost alignment (Needleman-Wunsch; insert/delete cost 1). Pairs (old_i, new_j), None = gap."""
    n, m = len(old), len(new)
    sub = [[_sub_cost(a, b, tol_mm, tol_deg, gate_mm) for b in new] for a in old]
    cost = [[float(i + j) if i == 0 or j == 0 else math.inf for j in range(m + 1)] for i in range(n + 1)]
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            cost[i][j] = min(cost[i - 1][j - 1] + sub[i - 1][j - 1],
                             cost[i - 1][j] + 1.0, cost[i][j - 1] + 1.0)
    pairs: list[tuple[int | None, int | None]] = []
    i, j = n, m
    while i > 0 or j > 0:
        if i > 0 and j > 0 and math.isclose(cost[i][j], cost[i - 1][j - 1] + sub[i - 1][j - 1]):
            pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif i > 0 and math.isclose(cost[i][j], cost[i - 1][j] + 1.0):
            pairs.append((i - 1, None))
            i -= 1
        else:
            pairs.append((None, j - 1))
            j -= 1
    pairs.reverse()
    return pairs


def diff_movelists(old: MoveList, new: MoveList, tol_mm: float = 0.1, tol_deg: float = 0.1, *,
                   speed_tol_mm_s: float = 0.01, pair_gate_mm: float = 25.0) -> MoveListDiff:
    """Compare ``old`` (e.g. the move list recorded at the time) with ``new`` (e.g. a reprocessed one).

    Targets and via points count as moved beyond ``tol_mm`` (position) or ``tol_deg`` (orientation); the weld
    speed beyond ``speed_tol_mm_s``; home joints beyond ``tol_deg``.
    """
    header: list[str] = []
    if abs(old.speed_mm_s - new.speed_mm_s) > speed_tol_mm_s:
        header.append(f"speed {old.speed_mm_s:.3f} -> {new.speed_mm_s:.3f} mm/s")
    if old.direction != new.direction:
        header.append(f"direction {old.direction} -> {new.direction}")
    home_d = [abs(a - b) for a, b in zip(old.home_joints_deg, new.home_joints_deg, strict=True)]
    if max(home_d) > tol_deg:
        header.append("home " + ", ".join(f"{x:.1f}" for x in old.home_joints_deg) + " -> "
                      + ", ".join(f"{x:.1f}" for x in new.home_joints_deg) + " deg")

    changes: list[MoveChange] = []
    max_mm = max_deg = 0.0
    for i, j in _align(old.moves, new.moves, tol_mm, tol_deg, pair_gate_mm):
        if i is None:
            assert j is not None
            changes.append(MoveChange("added", None, j, new.moves[j]))
        elif j is None:
            changes.append(MoveChange("removed", i, None, old.moves[i]))
        else:
            details, moved, turned = compare_moves(old.moves[i], new.moves[j], tol_mm, tol_deg)
            max_mm, max_deg = max(max_mm, moved), max(max_deg, turned)
            if details:
                changes.append(MoveChange("changed", i, j, new.moves[j], tuple(details), moved, turned))
    counts = {k: sum(1 for c in changes if c.change == k) for k in ("added", "removed", "changed")}
    return MoveListDiff(len(old.moves), len(new.moves), tuple(changes), tuple(header), tol_mm, tol_deg,
                        max_mm, max_deg, counts)
