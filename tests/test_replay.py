"""smartweldd replay and the move-list diff it reports (smartweldd.diagnostics.compare)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from smartweldd.diagnostics.compare import diff_movelists
from smartweldd.movelist import Move, MoveList, RobTarget

DOWN = (0.0, 1.0, 0.0, 0.0)  # tool z along base -z


def _rt(x: float, y: float, z: float = 20.0, quat: tuple[float, ...] = DOWN) -> RobTarget:
    return RobTarget((x, y, z), quat, (0, 0, 0, 0))  # type: ignore[arg-type]


def _program(wp: int = 1, dx: float = 0.0) -> list[Move]:
    return [
        Move("MoveJ", "approach", wp, _rt(500 + dx, 0, 70)),
        Move("MoveL", "approach", wp, _rt(500 + dx, 0)),
        Move("MoveL", "weld", wp, _rt(600 + dx, 0)),
        Move("MoveC", "weld", wp, _rt(600 + dx, 100), _rt(650 + dx, 50)),
        Move("MoveJ", "weld", wp, _rt(600 + dx, 100)),
        Move("MoveL", "weld", wp, _rt(500 + dx, 100)),
        Move("MoveL", "depart", wp, _rt(500 + dx, 100, 70)),
    ]


def _ml(moves: list[Move], speed: float = 8.0) -> MoveList:
    return MoveList(speed, "ccw", (0.0, 0.0, 30.0, 0.0, 60.0, -180.0), tuple(moves))


def _shift(m: Move, dx: float = 0.0, *, via_dx: float = 0.0) -> Move:
    t = m.target
    via = m.via
    if via is not None and via_dx:
        via = dataclasses.replace(via, pos_mm=(via.pos_mm[0] + via_dx, via.pos_mm[1], via.pos_mm[2]))
    return dataclasses.replace(m, target=dataclasses.replace(t, pos_mm=(t.pos_mm[0] + dx, *t.pos_mm[1:])),
                               via=via)


def test_identical_lists_are_equal() -> None:
    a = _ml(_program(1) + _program(2, 200))
    d = diff_movelists(a, MoveList.from_dict(a.to_dict()))
    assert d.equal and not d.changes
    assert d.max_moved_mm == 0.0
    assert "equal" in d.render()


def test_moves_within_tolerance_are_equal() -> None:
    a = _ml(_program())
    b = _ml([_shift(m, 0.09) for m in _program()])
    d = diff_movelists(a, b)
    assert d.equal
    assert math.isclose(d.max_moved_mm, 0.09, abs_tol=1e-9)


def test_moved_target_beyond_tolerance_is_reported() -> None:
    moves = _program()
    moves[2] = _shift(moves[2], 0.15)
    d = diff_movelists(_ml(_program()), _ml(moves))
    assert not d.equal
    assert [(c.change, c.old_index, c.new_index) for c in d.changes] == [("changed", 2, 2)]
    assert "target moved 0.150 mm" in d.render()


def test_moved_via_point_is_reported() -> None:
    moves = _program()
    moves[3] = _shift(moves[3], via_dx=0.5)
    d = diff_movelists(_ml(_program()), _ml(moves))
    assert [c.old_index for c in d.changes] == [3]
    assert "via moved 0.500 mm" in d.changes[0].details


def test_turned_target_beyond_tolerance_is_reported() -> None:
    moves = _program()
    a = math.radians(0.2) / 2  # 0.2 deg about base z on top of the vertical torch
    q = (0.0, math.cos(a), math.sin(a), 0.0)
    moves[5] = dataclasses.replace(moves[5], target=dataclasses.replace(moves[5].target, quat_wxyz=q))
    d = diff_movelists(_ml(_program()), _ml(moves))
    assert [c.old_index for c in d.changes] == [5]
    assert math.isclose(d.changes[0].turned_deg, 0.2, abs_tol=1e-6)


def test_inserted_move_is_one_addition_not_a_cascade() -> None:
    old = _program()
    new = [*old[:3], Move("MoveL", "weld", 1, _rt(610, 0)), *old[3:]]
    d = diff_movelists(_ml(old), _ml(new))
    assert [(c.change, c.new_index) for c in d.changes] == [("added", 3)]
    assert d.counts == {"added": 1, "removed": 0, "changed": 0}


def test_removed_move_and_kind_change() -> None:
    old = _program()
    new = [*old[:4], *old[5:]]  # the corner MoveJ is gone
    d = diff_movelists(_ml(old), _ml(new))
    assert [(c.change, c.old_index) for c in d.changes] == [("removed", 4)]
    kind = [*old[:2], dataclasses.replace(old[2], kind="MoveJ"), *old[3:]]
    d = diff_movelists(_ml(old), _ml(kind))
    assert [c.change for c in d.changes] == ["changed"]
    assert "kind MoveL -> MoveJ" in d.changes[0].details


def test_far_moved_workpiece_counts_as_removed_and_added() -> None:
    d = diff_movelists(_ml(_program(1) + _program(2, 200)), _ml(_program(1) + _program(2, 700)))
    assert d.counts["removed"] == 7 and d.counts["added"] == 7 and d.counts["changed"] == 0


def test_header_differences() -> None:
    d = diff_movelists(_ml(_program(), 8.0), _ml(_program(), 8.5))
    assert not d.equal and d.header == ("speed 8.000 -> 8.500 mm/s",)
    ccw = _ml(_program())
    cw = dataclasses.replace(ccw, direction="cw", home_joints_deg=(0.0, 0.0, 30.0, 0.0, 60.0, 180.0))
    d = diff_movelists(ccw, cw)
    assert any(h.startswith("direction ccw -> cw") for h in d.header)
    assert any(h.startswith("home") for h in d.header)


@pytest.mark.parametrize("n", [60, 150])
def test_alignment_is_fast_enough(n: int) -> None:
    import time

    old = [m for k in range(n // 7 + 1) for m in _program(k + 1, 200 * k)][:n]
    new = [_shift(m, 0.3) for m in old]
    t0 = time.perf_counter()
    d = diff_movelists(_ml(old), _ml(new))
    assert time.perf_counter() - t0 < 2.0
    assert d.counts["changed"] == n
