"""Incremental processing (issue 10): the samples fed while recording, the stop press gives the batch result.

Every seam family once, as the daemon's worker sees a demonstration: 100 Hz, in batches of 0.1 s, three
workpieces. The move list from :meth:`IncrementalSession.finish` must be the one :func:`process` gives for the
whole recording, and the snapshot must really have been used (else the test proves nothing about it).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from smartweldd.config import Config, TorchConfig
from smartweldd.pipeline import blocks
from smartweldd.pipeline import filtering as flt
from smartweldd.pipeline import process as process_mod
from smartweldd.pipeline.extract import extract_seam
from smartweldd.pipeline.incremental import IncrementalFK, IncrementalSession, session_feed, session_finish
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.process import ProcessInfeasibleError, ProcessResult, process
from smartweldd.pipeline.recording import Recording, validate_recording
from smartweldd.sim.demo import make_case
from smartweldd.sim.seams import FAMILIES

CFG = Config()
BATCH = 10  # samples per feed: 0.1 s at the daemon's 100 Hz stream


def _case(family: str, seed: int = 3, rate_hz: float = 100.0) -> tuple[Recording, Pattern]:
    c = make_case(family, seed, "novice", rate_hz, pattern="mixed3")
    return c.recording, Pattern.from_dict({"workpieces": c.truth["pattern"]})


def _either(fn: object, *args: object) -> ProcessResult:
    try:
        return fn(*args)  # type: ignore[operator, no-any-return]
    except ProcessInfeasibleError as exc:
        return exc.result


def _fed(rec: Recording, pattern: Pattern, cfg: Config = CFG, upto: int | None = None) -> IncrementalSession:
    s = IncrementalSession(cfg, pattern)
    n = len(rec.t_s) if upto is None else upto
    for a in range(0, n, BATCH):
        b = min(n, a + BATCH)
        s.add(rec.t_s[a:b], rec.q_deg[a:b])
    return s


def test_incremental_fk_is_the_batch_tool_path_bit_for_bit() -> None:
    rec, _ = _case("slot")
    fk = IncrementalFK(CFG.robot.model())
    for a, b in ((0, 7), (7, 4200), (4200, 4201), (4201, len(rec.t_s))):
        fk.add(rec.q_deg[a:b])
    want = flt.tool_path(rec.q_deg, CFG.robot.model())
    got = fk.tool_path()
    for f in ("pos_mm", "heading_rad", "tilt_deg"):
        assert np.array_equal(getattr(got, f), getattr(want, f)), f


@pytest.mark.parametrize("family", FAMILIES)
def test_incremental_gives_the_batch_move_list(family: str) -> None:
    rec, pattern = _case(family)
    batch = _either(process, rec, pattern, CFG)
    s = _fed(rec, pattern)
    assert s.snapshots >= 1, "no snapshot while recording"
    got = _either(s.finish, rec)
    assert got.movelist.to_dict() == batch.movelist.to_dict()
    assert got.report.ok == batch.report.ok
    assert got.report.problems == batch.report.problems
    assert got.seam == batch.seam
    # the diagnostics cover the whole recording, not the snapshot's part of it
    assert len(got.seam.diagnostics["t_s"]) == len(rec.t_s)
    # the program was planned before the stop press (an open seam's end anchor reads only the first 0.4 s of
    # the end dwell, which the snapshot at the settle has)
    assert got.timings["incremental"] == 2.0
    assert got.timings["plan_s"] == 0.0


def test_an_open_seam_snapshot_without_its_whole_end_anchor_is_re_fitted_at_the_stop() -> None:
    # the session treats the end anchor as longer than the settle: the end dwell's snapshot then lacks part
    # of what the fit reads, so the stop press re-fits from the snapshot's segmentation (and plans)
    rec, pattern = _case("open")
    s = IncrementalSession(CFG, pattern)
    s.tun = dataclasses.replace(s.tun, end_anchor_s=s.settle_s + 0.5)
    for a in range(0, len(rec.t_s), BATCH):
        s.add(rec.t_s[a:a + BATCH], rec.q_deg[a:a + BATCH])
    got = _either(s.finish, rec)
    assert got.timings["incremental"] == 1.0
    assert got.timings["plan_s"] > 0.0
    assert got.movelist.to_dict() == _either(process, rec, pattern, CFG).movelist.to_dict()


def test_demonstrated_torch_angles_also_give_the_batch_move_list() -> None:
    cfg = CFG.model_copy(update={"torch": TorchConfig(mode="demonstrated")})
    rec, pattern = _case("rounded_rect")
    batch = _either(process, rec, pattern, cfg)
    got = _either(_fed(rec, pattern, cfg).finish, rec)
    assert got.movelist.to_dict() == batch.movelist.to_dict()
    assert "torch" in got.movelist.extras


def test_a_stop_in_mid_motion_is_processed_from_the_fed_fk() -> None:
    # no end dwell: the last snapshot (at a corner) proves nothing, the whole seam is extracted at the stop
    full, pattern = _case("polygon")
    rec = validate_recording(full.t_s[: len(full.t_s) * 2 // 3], full.q_deg[: len(full.t_s) * 2 // 3])
    s = _fed(rec, pattern)
    got = _either(s.finish, rec)
    assert got.timings["incremental"] == 0.0
    assert got.movelist.to_dict() == _either(process, rec, pattern, CFG).movelist.to_dict()


def test_samples_that_differ_from_the_fed_ones_are_processed_from_scratch() -> None:
    rec, pattern = _case("lshape")
    s = _fed(rec, pattern, upto=len(rec.t_s) // 2)
    q = rec.q_deg.copy()
    q[5, 2] += 0.01  # not the recording that was fed
    other = validate_recording(rec.t_s, q)
    got = _either(s.finish, other)
    assert "incremental" not in got.timings
    assert got.movelist.to_dict() == _either(process, other, pattern, CFG).movelist.to_dict()


def test_the_worker_session_feeds_in_order_and_ends_at_the_stop() -> None:
    rec, pattern = _case("kinks")
    assert session_feed("demo#1", rec.t_s[:BATCH], rec.q_deg[:BATCH], 0, CFG, pattern) is not None
    # a batch that does not follow the last one (a lost batch): refused, the stop press starts afresh
    assert session_feed("demo#1", rec.t_s[2 * BATCH:3 * BATCH], rec.q_deg[2 * BATCH:3 * BATCH], 2 * BATCH) is None
    assert session_feed("other#2", rec.t_s[BATCH:2 * BATCH], rec.q_deg[BATCH:2 * BATCH], BATCH) is None
    with pytest.raises(ValueError, match="config and pattern"):
        session_feed("demo#1", rec.t_s[:BATCH], rec.q_deg[:BATCH], 0)
    for a in range(0, len(rec.t_s), BATCH):
        assert session_feed("demo#2", rec.t_s[a:a + BATCH], rec.q_deg[a:a + BATCH], a,
                            CFG if a == 0 else None, pattern if a == 0 else None) is not None
    got = _either(session_finish, "demo#2", rec, pattern, CFG)
    assert got.timings["incremental"] == 2.0
    # the session ended with that stop: the same key again is processed from scratch, with the same result
    again = _either(session_finish, "demo#2", rec, pattern, CFG)
    assert "incremental" not in again.timings
    assert again.movelist.to_dict() == got.movelist.to_dict()


def test_another_config_at_the_stop_is_processed_with_that_config() -> None:
    rec, pattern = _case("wp2")
    for a in range(0, len(rec.t_s), BATCH):
        session_feed("d#3", rec.t_s[a:a + BATCH], rec.q_deg[a:a + BATCH], a, CFG if a == 0 else None,
                     pattern if a == 0 else None)
    cfg = CFG.model_copy(update={"pipeline": CFG.pipeline.model_copy(update={"plan_j6_margin_deg": 30.0})})
    got = _either(session_finish, "d#3", rec, pattern, cfg)
    assert "incremental" not in got.timings


def test_fed_when_the_session_asks_the_end_snapshot_is_taken_at_the_settle() -> None:
    # the daemon feeds a batch when next_look_s says the rest's look is due, not only every 0.1 s: the end
    # dwell's snapshot then sees exactly the samples up to the settle, and the stop press still gives the batch
    rec, pattern = _case("polygon")
    s = IncrementalSession(CFG, pattern)
    n, asked = 0, 0
    while n < len(rec.t_s):
        m = n + BATCH
        if n and s.next_look_s < BATCH * 0.01:
            m = max(n + 1, int(np.searchsorted(rec.t_s, rec.t_s[n - 1] + s.next_look_s, side="left")) + 1)
            asked += 1
        s.add(rec.t_s[n:m], rec.q_deg[n:m])
        n = min(m, len(rec.t_s))
    assert asked > 0, "the session never asked for a batch before the tick"
    snap = s.snapshot
    assert snap is not None
    tr = snap.extraction.track
    age = tr.t_s[-1] - tr.t_s[tr.last_moving]
    # within a few samples of the settle (the last moving sample itself can still move back by a sample or
    # two between the look that timed it and the look); a 0.1 s tick would have been up to 0.1 s late
    assert s.settle_s - 0.005 <= age < s.settle_s + 0.05
    got = _either(s.finish, rec)
    assert got.timings["incremental"] == 2.0
    assert got.movelist.to_dict() == _either(process, rec, pattern, CFG).movelist.to_dict()


def test_walks_seeded_from_the_snapshot_before_give_the_batch_move_list(monkeypatch: pytest.MonkeyPatch) -> None:
    # a long recording (process.long_recording) plans each snapshot's walks from the joints of the one before
    # (feasibility.WalkHints); here every recording counts as long, and the 60 s demonstration's move list
    # must still be process()'s, its joints process()'s to the IK tolerance
    monkeypatch.setattr(process_mod, "LONG_RECORDING_S", 0.0)
    rec, pattern = _case("wp3")
    s = _fed(rec, pattern)
    assert s.snapshots >= 2
    got = _either(s.finish, rec)
    want = _either(process, rec, pattern, CFG)
    assert got.timings["incremental"] == 2.0  # planned before the press
    assert s._programs[0][3][3]["walks_seeded"] > 0
    assert got.movelist.to_dict() == want.movelist.to_dict()
    assert got.report.problems == want.report.problems
    np.testing.assert_allclose(got.report.joint_trajectory_deg, want.report.joint_trajectory_deg, atol=1e-3)


def test_a_long_recording_is_extracted_in_blocks_reused_between_snapshots(monkeypatch: pytest.MonkeyPatch) -> None:
    # issue 10: past blocks.LONG_RECORDING_S the seam is extracted in blocks of at least blocks.BLOCK_MIN_S,
    # each from its own slice of the track; the session keeps them and re-extracts only a block whose slice
    # changed, and reuses the earlier program's walks of the runs that did not (feasibility.WalkHints.exact).
    # The stop press must still give process()'s move list, and the reuse must really have happened. The
    # 27 s open seam played back and forth for 3 min (the perf benchmark's long demonstration, at 100 Hz);
    # counted long from 100 s on (not 180 s), so that the session takes several long snapshots
    from smartweldd.bench.perf import whole_passes

    monkeypatch.setattr(blocks, "LONG_RECORDING_S", 100.0)
    monkeypatch.setattr(process_mod, "LONG_RECORDING_S", 100.0)
    c = make_case("open", 5, "novice", 100.0, pattern="mixed3")
    rec = whole_passes(c.recording, 185.0)
    pattern = Pattern.from_dict({"workpieces": c.truth["pattern"]})
    assert rec.duration_s > blocks.LONG_RECORDING_S
    want = _either(process, rec, pattern, CFG)
    s = _fed(rec, pattern)
    got = _either(s.finish, rec)
    assert got.movelist.to_dict() == want.movelist.to_dict()
    assert got.report.problems == want.report.problems
    assert got.seam.segments == want.seam.segments and got.seam.review == want.seam.review
    assert got.timings["incremental"] == 2.0  # planned before the press
    spans = [(b["i0"], b["i1"]) for b in want.seam.diagnostics["blocks"]]  # type: ignore[union-attr]
    assert len(spans) >= 3 and spans[0][0] == 0 and spans[-1][1] == len(rec.t_s)
    assert all(x[1] == y[0] for x, y in itertools.pairwise(spans))
    assert s._blocks.hits > 0  # blocks taken from the snapshot before
    assert s._programs[0][3][3]["walks_carried"] > 0  # and walks
    # every block boundary is a corner (a MoveJ re-orientation)
    n_seg = np.cumsum([b["segments"] for b in want.seam.diagnostics["blocks"]])  # type: ignore[union-attr]
    assert all(want.seam.corner_after[k - 1] for k in n_seg[:-1])
    # a block's extraction depends on its slice of the track alone: the recording cut in the dwell where its
    # last block starts has the whole recording's segments bit for bit, but for its two ends (the head's
    # first segment starts where the head closes, at its start; its last ends at the head's end)
    head = validate_recording(rec.t_s[:spans[-1][0]], rec.q_deg[:spans[-1][0]], "<head>")
    assert blocks.is_long(head.duration_s)
    seam_head = extract_seam(head, CFG.pipeline, CFG.robot.model())
    k = int(n_seg[-2])
    assert len(seam_head.segments) == k
    assert seam_head.segments[1:k - 1] == want.seam.segments[1:k - 1]
