"""Incremental processing: most of the pipeline runs while the operator records, the stop press only checks.

Issue 10: the operator presses stop and waits for the program; extracting, planning and checking a minute
of recording with three workpieces takes 0.2-0.35 s of CPU, and the HMI should have the move list 100 ms
after the press. The work is therefore moved before the press, into the pipeline worker, which is idle
while the operator records:

- **FK as the samples arrive.** :class:`IncrementalSession` computes the tool pose of every sample when it
  comes in (the FK of one sample does not depend on any other), so the stop press never pays for it.
- **A snapshot at every settled dwell.** Whenever the torch has come to rest (a corner, or the end of the
  seam), the stages of :func:`smartweldd.pipeline.extract.extract_seam` run on the recording so far, and
  its program is planned and checked too (:func:`process.program_for_demo`).
- **A program is planned once per seam.** Planning and checking depend on nothing but the seam (with its torch
  angles), the pattern and the config, so a seam equal to one planned before takes that program.
- **At the stop press, only what the end of the recording changes is redone.** The stages read the track
  only up to its last moving sample, and an open seam's end anchor the first ``Tuning.end_anchor_s`` (0.4 s)
  of the end dwell, which the snapshot at the settle (0.42 s) has. So when the full recording's track is
  bit-for-bit the snapshot's up to its last moving sample, and nothing moves after it, the snapshot's
  stretches and segmentation are the batch ones, and so is its whole result (only the diagnostics, which
  cover every sample, are rebuilt). Otherwise the fit is redone from the snapshot's segmentation (a snapshot
  taken before its end anchor was complete), or everything from the cached FK.

The result is the batch :func:`process.process` result, not an approximation of it: every reuse is taken only
after an exact comparison of its inputs, and ``tests/test_incremental.py`` checks that the two give the same
move list on a demonstration of every seam family. Pure: no I/O; the daemon's worker process holds one
session (:func:`session_feed`, :func:`session_finish`).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import Config
from smartweldd.errors import SmartweldError
from smartweldd.kinematics import fk
from smartweldd.movelist import MoveList
from smartweldd.pipeline import filtering as flt
from smartweldd.pipeline import process as process_mod
from smartweldd.pipeline.blocks import Block, BlockCache, extract_blocks, is_long, join_blocks
from smartweldd.pipeline.extract import (
    FittedSeam,
    Segmentation,
    ToolTrack,
    cut_stretches,
    end_dwell_stop,
    fit_and_review,
    seam_of,
    segment_stretches,
    track_tool,
)
from smartweldd.pipeline.feasibility import FeasibilityReport, WalkCache, WalkHints
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.pieces import Stretch
from smartweldd.pipeline.process import ProcessResult, checked_result, process, program_for_demo
from smartweldd.pipeline.recording import Recording, validate_recording
from smartweldd.pipeline.robust import median
from smartweldd.pipeline.seam import Seam
from smartweldd.pipeline.torch import torch_for_seam, torch_summary
from smartweldd.pipeline.tuning import tuning_from_config

Array = NDArray[np.float64]

#: the ToolTrack fields the stages read up to the last moving sample (``pos_mm`` is the FK: equal anyway)
_TRACK_FIELDS = ("pos_mm", "filtered_mm", "vel_mm_s", "speed_mm_s", "heading_rad", "tilt_deg")


class IncrementalFK:
    """The FK of a growing recording, one chunk at a time; :meth:`tool_path` equals ``flt.tool_path``."""

    def __init__(self, model: object) -> None:
        self.model = model
        self._pos = np.empty((0, 3))
        self._xy = np.empty((0, 2))   # the tool x axis in the table plane
        self._tz = np.empty(0)        # the tool z axis's z component
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def add(self, q_deg: Array) -> None:
        q = np.atleast_2d(q_deg)
        if self._n + len(q) > len(self._tz):
            cap = max(4096, 2 * (self._n + len(q)))
            self._pos = _grown(self._pos, cap, self._n)
            self._xy = _grown(self._xy, cap, self._n)
            self._tz = _grown(self._tz, cap, self._n)
        for a in range(0, len(q), flt.FK_CHUNK):
            T = fk(q[a:a + flt.FK_CHUNK], self.model)  # type: ignore[arg-type]
            b = self._n + a
            m = len(T)
            self._pos[b:b + m] = T[:, :3, 3]
            self._xy[b:b + m] = T[:, :2, 0]
            self._tz[b:b + m] = T[:, 2, 2]
        self._n += len(q)

    def tool_path(self, n: int | None = None) -> flt.ToolPath:
        """The tool path of the first ``n`` samples (all by default), exactly as ``flt.tool_path`` gives it."""
        n = self._n if n is None else n
        xy = self._xy[:n]
        heading = np.unwrap(np.arctan2(xy[:, 1], xy[:, 0]))
        tilt = np.degrees(np.arccos(np.clip(-self._tz[:n], -1.0, 1.0)))
        return flt.ToolPath(pos_mm=self._pos[:n].copy(), heading_rad=heading, tilt_deg=tilt)

    def recent_pos(self, k: int) -> Array:
        return self._pos[max(0, self._n - k):self._n]


def _grown(a: Array, cap: int, n: int) -> Array:
    out = np.empty((cap, *a.shape[1:]))
    out[:n] = a[:n]
    return out


@dataclass
class Extraction:
    """The stages' results for one recording: the track, the stretches and the segmentation before fitting
    (the fit edits its pieces in place, so a copy is kept for a redo of the tail), the fitted stages, the seam.
    A long recording's (:mod:`smartweldd.pipeline.blocks`) has its blocks instead (and no stretches,
    segmentation nor fitted stages of its own)."""

    track: ToolTrack
    stretches: list[Stretch]
    segmentation: Segmentation | None
    fitted: FittedSeam | None
    seam: Seam
    blocks: list[Block] | None = None


def extract_stages(rec: Recording, cfg: Config, tr: ToolTrack, reuse: Extraction | None = None, *,
                   refit: bool = True, block_cache: BlockCache | None = None) -> Extraction:
    """:func:`extract.extract_seam`'s stages in its order from the track ``tr``.

    ``reuse``: an extraction whose track is ``tr`` up to the last moving sample (:func:`settled_equal`); its
    stretches and segmentation are taken instead of computed, and with ``refit`` False its fitted stages too
    (valid when the fit had every sample it reads: after the last moving sample, only an open seam's end
    anchor reads the first ``end_anchor_s`` of the end dwell). Only the seam is then rebuilt, for its
    diagnostics of every sample.

    A long recording (:func:`blocks.is_long`) is extracted in blocks, as :func:`extract.extract_seam` does it:
    each block taken from ``block_cache`` when its slice of the track is the cached one bit for bit, or, with
    ``reuse`` and ``refit`` False, every block from ``reuse`` (the same argument: the last block reads no
    sample past the end anchor either).
    """
    tun = tuning_from_config(cfg.pipeline)
    if is_long(rec.duration_s):
        if reuse is not None and not refit and reuse.blocks is not None:
            bl = reuse.blocks
        else:
            bl = extract_blocks(tr, tun, rec.source, block_cache)
        return Extraction(tr, [], None, None, join_blocks(rec, tr, bl, tun), blocks=bl)
    if reuse is None or reuse.segmentation is None:
        st = cut_stretches(tr, tun, rec.source)
        seg0 = segment_stretches(tr, st, tun)
    else:
        st, seg0 = reuse.stretches, reuse.segmentation
    if reuse is not None and not refit and reuse.fitted is not None:
        fitted = reuse.fitted
    else:
        st_fit, seg = copy.deepcopy((st, seg0))  # the fit edits the pieces (and may edit stretches) in place
        fitted = fit_and_review(tr, st_fit, seg, tun)
    return Extraction(tr, st, seg0, fitted, seam_of(rec, tr, fitted))


def settled_equal(a: ToolTrack, b: ToolTrack) -> bool:
    """True when the two tracks agree bit for bit up to their (common) last moving sample and neither moves
    after it: the stages then see the same demonstration, except for an open seam's end dwell."""
    if not (a.moving.any() and b.moving.any()):
        return False
    lm = a.last_moving
    if b.last_moving != lm:
        return False
    n = lm + 2  # the heading is interpolated between a stretch's last sample and the next
    if len(a.t_s) < n or len(b.t_s) < n:
        return False
    if not (np.array_equal(a.moving[:n], b.moving[:n]) and np.array_equal(a.t_s[:n], b.t_s[:n])):
        return False
    return all(np.array_equal(getattr(a, f)[:n], getattr(b, f)[:n]) for f in _TRACK_FIELDS)


#: a seam's program: the seam with its torch angles, the move list, its check, the timings
Program = tuple[Seam, MoveList, FeasibilityReport, dict[str, float]]


@dataclass
class Snapshot:
    """The extraction of the recording up to sample ``n`` (and how long it took, with the planning, if any)."""

    n: int
    extraction: Extraction
    duration_s: float


#: a snapshot taking more CPU than this (s) is followed by a pause of this many times that (recording time);
#: CPU, not wall time: on a loaded machine a 0.3 s snapshot takes seconds, and pausing then would skip the
#: snapshot of the end dwell
_SLOW_SNAPSHOT_S = 2.0
_SLOW_SNAPSHOT_GAP = 4.0
#: when a rest is looked at, as the time since its last moving sample, past the exact settle (s): a fidget at
#: the end of a dwell is only known as one once it is over, so a few more looks follow the first
_LOOKS_AFTER_SETTLE_S = (0.0, 0.1, 0.3, 0.6)
#: a rest whose track cannot be looked at yet (no movement so far) is looked at again after this, s
_LOOK_AGAIN_S = 0.1


class IncrementalSession:
    """One demonstration, fed while it is recorded: :meth:`add` the samples, then :meth:`finish` at the stop.

    :meth:`add` takes a snapshot (:class:`Snapshot`) when the torch has been at rest for ``settle_s`` and the
    track changed since the last one. ``settle_s`` is past the chord-speed half window (0.2 s) of the dwell
    detector plus the smoothing half window (0.2 s) of the positions it is computed from, so the last moving
    sample no longer depends on samples still to come. Measured on the families' 250 Hz demonstrations: from
    0.40 s after it on, the track was the final one for all eight; before, the last moving sample flickered
    by 1-2 samples (an earlier, speculative snapshot at 0.22-0.3 s, tried for issue 10, matched the final
    seam too rarely to pay: when it missed, the exact one had to plan again behind it).

    :attr:`next_look_s` says when the session wants the samples next (the daemon feeds them then rather than
    at its next 0.1 s tick, which would start the end dwell's snapshot up to 0.1 s late).
    """

    def __init__(self, cfg: Config, pattern: Pattern, *, settle_s: float = 0.42, still_s: float = 0.2,
                 still_mm: float = 0.5) -> None:
        self.cfg, self.pattern = cfg, pattern
        #: the walks of the last program of a long recording (:func:`process.long_recording`), seeds for the next
        self._hints: WalkHints | None = None
        #: the blocks of a long recording's extraction (:mod:`smartweldd.pipeline.blocks`), reused while equal
        self._blocks = BlockCache()
        self.model = cfg.robot.model()
        self.tun = tuning_from_config(cfg.pipeline)
        #: the raw TCP within ``still_mm`` for ``still_s`` is a rest worth a look at the track: shorter than
        #: ``settle_s``, so that look (which finds the last moving sample) comes before the settle, and the
        #: exact look can be timed to it
        self.settle_s, self.still_s, self.still_mm = settle_s, still_s, still_mm
        self.fk = IncrementalFK(self.model)
        self._t = np.empty(0)
        self._q = np.empty((0, 6))
        self._n = 0
        self.snapshot: Snapshot | None = None
        #: snapshots taken, and the seconds they took (the work moved before the stop press)
        self.snapshots = 0
        self.snapshot_s = 0.0
        #: the sample time of the next look at the current rest (None: not at rest; inf: none until the torch
        #: moves again)
        self._rest_from: float | None = None
        #: no snapshot before this sample time (after a slow one)
        self._quiet_until = -np.inf
        #: the last two seams planned (with their torch summaries) and their programs
        self._programs: list[tuple[Seam, object, bool, Program]] = []

    def __len__(self) -> int:
        return self._n

    def add(self, t_s: Array, q_deg: Array) -> bool:
        """Append samples (their FK now); True when a snapshot was taken."""
        self._append(np.asarray(t_s, dtype=float), np.asarray(q_deg, dtype=float).reshape(-1, 6))
        return self._maybe_snapshot()

    def _append(self, t: Array, q: Array) -> None:
        if self._n + len(t) > len(self._t):
            cap = max(4096, 2 * (self._n + len(t)))
            self._t, self._q = _grown(self._t, cap, self._n), _grown(self._q, cap, self._n)
        self._t[self._n:self._n + len(t)] = t
        self._q[self._n:self._n + len(t)] = q
        self._n += len(t)
        self.fk.add(q)

    def _at_rest(self) -> bool:
        """A cheap look at the raw TCP before the full track: has it stayed within ``still_mm`` lately?"""
        if self._n < 2:
            return False
        dt = median(np.diff(self._t[max(0, self._n - 64):self._n]))
        k = round(self.still_s / dt) if dt > 0 else 0
        if k < 2 or self._n < 4 * k:
            return False
        p = self.fk.recent_pos(k)
        return bool(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)) < self.still_mm)

    def _maybe_snapshot(self) -> bool:
        if not self._at_rest():
            self._rest_from = None
            return False
        # while the torch rests: the exact look, then a few more (a later look can move the last moving sample:
        # a fidget at the end of a dwell is only known as one once it is over), then nothing until it moves
        t_now = float(self._t[self._n - 1])
        if t_now < self._quiet_until:
            return False
        if self._rest_from is None:
            self._rest_from = t_now
        if t_now < self._rest_from:
            return False
        got = self._track(self._n)
        if got is None:  # not moved yet (the torch on the first weld point): look again a little later
            self._rest_from = t_now + _LOOK_AGAIN_S
            return False
        rec, tr = got
        dt = median(np.diff(rec.t_s))
        t_last = float(tr.t_s[tr.last_moving])
        age = t_now - t_last
        if age < self.settle_s - dt / 2:
            # still moving as the dwell detector sees it: the looks start once it settles
            self._rest_from = t_last + self.settle_s
            return False
        later = [a for a in (self.settle_s + a for a in _LOOKS_AFTER_SETTLE_S) if a > age + dt / 2]
        self._rest_from = t_last + later[0] if later else np.inf
        return self._take(rec, tr, t_now)

    @property
    def next_look_s(self) -> float:
        """Seconds of recording after the last sample fed until the session looks at the rest again (inf: not
        before the torch moves; 0: at the next samples)."""
        if self._rest_from is None:
            return np.inf
        return max(0.0, max(self._rest_from, self._quiet_until) - float(self._t[self._n - 1]))

    def _track(self, n: int) -> tuple[Recording, ToolTrack] | None:
        """The first ``n`` samples and their track (None when they are no recording or never move)."""
        try:
            rec = validate_recording(self._t[:n], self._q[:n], "<recording so far>", copy=False)
            tr = track_tool(rec, self.tun, self.model, self.fk.tool_path(n))
        except SmartweldError:
            return None
        return (rec, tr) if tr.moving.any() else None

    def _take(self, rec: Recording, tr: ToolTrack, t_now: float) -> bool:
        """A snapshot of ``rec`` (track ``tr``) unless the last one saw the same; True when taken."""
        snap = self.snapshot
        if snap is not None and settled_equal(snap.extraction.track, tr):
            return False  # the same dwell: nothing new since the last snapshot
        t0, cpu0 = time.perf_counter(), time.process_time()
        try:
            ex = extract_stages(rec, self.cfg, tr, block_cache=self._blocks)
        except SmartweldError:
            return False  # too little seam so far; the stop press will say what is wrong, if anything
        if self._final(ex.seam, tr):  # else planned at the stop press
            self._program(ex.seam, rec.q_deg)
        dur, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        if cpu > _SLOW_SNAPSHOT_S:  # a long recording: keep the worker mostly free for the stop press
            self._quiet_until = t_now + _SLOW_SNAPSHOT_GAP * cpu
        ex.seam = replace(ex.seam, diagnostics={})  # only its geometry is compared later
        self.snapshot = Snapshot(len(rec.t_s), ex, dur)
        self.snapshots += 1
        self.snapshot_s += dur
        return True

    def _final(self, seam: Seam, tr: ToolTrack) -> bool:
        """True when the fit of ``seam`` (from track ``tr``) read every sample it ever will: a closed seam reads
        none after the last moving sample, an open one the first ``end_anchor_s`` of its end dwell (its end
        anchor), which must all be in ``tr``."""
        if seam.closed:
            return True
        return float(tr.t_s[-1]) >= float(tr.t_s[tr.last_moving]) + self.tun.end_anchor_s

    def matches(self, rec: Recording) -> bool:
        """True when ``rec`` starts with the samples fed so far."""
        n = self._n
        return len(rec.t_s) >= n and np.array_equal(rec.t_s[:n], self._t[:n]) and \
            np.array_equal(rec.q_deg[:n], self._q[:n])

    def finish(self, rec: Recording) -> ProcessResult:
        """The batch result for the whole recording ``rec`` (which must start with the samples fed; else it
        is processed from scratch), reusing whatever the last snapshot proves unchanged."""
        t0, cpu0 = time.perf_counter(), time.process_time()
        if not self.matches(rec):
            return process(rec, self.pattern, self.cfg)
        if len(rec.t_s) > self._n:
            self._append(rec.t_s[self._n:], rec.q_deg[self._n:])
        tool = self.fk.tool_path(len(rec.t_s))
        tr = track_tool(rec, self.tun, self.model, tool)
        snap = self.snapshot
        reuse = snap is not None and settled_equal(snap.extraction.track, tr)
        # the same samples up to the end of what the fit read (end_dwell_stop <= the snapshot's samples: equal
        # FK of equal joints, checked by matches()), so its fitted stages are the batch ones
        final = snap is not None and reuse and self._final(snap.extraction.seam, snap.extraction.track) and \
            end_dwell_stop(tr, self.tun) <= snap.n
        ex = extract_stages(rec, self.cfg, tr, reuse=snap.extraction if snap is not None and reuse else None,
                            refit=not final, block_cache=self._blocks)
        t1 = time.perf_counter()
        (seam, ml, report, timings), planned_before = self._program(ex.seam, rec.q_deg)
        if planned_before:
            seam = replace(seam, diagnostics=ex.seam.diagnostics)  # the diagnostics cover every sample
            timings = {"extract_s": t1 - t0, "plan_s": 0.0, "check_s": 0.0, "planned_before_s":
                       timings.get("plan_s", 0.0) + timings.get("check_s", 0.0)}
        else:
            timings = {"extract_s": t1 - t0, **timings}
        # the CPU time too: on a loaded machine the wall time says more about the other jobs than about this
        timings.update({"incremental": 2.0 if final else float(reuse), "snapshots": float(self.snapshots),
                        "snapshots_s": self.snapshot_s, "stop_cpu_s": time.process_time() - cpu0,
                        "total_s": time.perf_counter() - t0})
        return checked_result(ProcessResult(seam, ml, report, timings))

    def _program(self, seam: Seam, q_deg: Array) -> tuple[Program, bool]:
        """:func:`process.program_for_demo` of ``seam``, or the program planned earlier for the same seam with
        the same torch angles (a program depends on nothing else); True when it was planned earlier."""
        seam_t, fits = torch_for_seam(seam, q_deg, self.cfg.torch, self.model)
        summary = None if self.cfg.torch.mode == "vertical" else torch_summary(seam_t, self.cfg.torch, fits)
        # a long recording is planned as process() plans it (long_recording: its confdata read to the IK
        # tolerance), its walks seeded from the last snapshot's program, its own kept as seeds for the next
        warm = process_mod.long_recording(float(self._t[len(q_deg) - 1] - self._t[0]))
        for prev_seam, prev_summary, prev_warm, prog in self._programs:
            if prev_seam == seam_t and prev_summary == summary and prev_warm == warm:
                return prog, True
        cache = WalkCache(hints=self._hints or WalkHints(())) if warm else WalkCache()
        prog = program_for_demo(seam, q_deg, self.pattern, self.cfg, self.model, cache=cache)
        # any program's walks seed the next long one's (a walk planned without hints is the sequential one)
        self._hints = WalkHints.of(cache, max_step_deg=self.cfg.pipeline.feas_max_joint_step_deg / 2,
                                   min_manipulability=2 * self.cfg.pipeline.feas_min_manipulability)
        # kept without the diagnostics (arrays over every sample: 70 MB for an hour at 250 Hz); the caller
        # puts the current ones back
        kept = replace(prog[0], diagnostics={})
        self._programs = [(kept, summary, warm, (kept, *prog[1:])), *self._programs[:1]]
        return prog, False


# ------------------------------------------------------------------------------------------ the worker's session
# The daemon's pipeline worker (a child process) holds the session of the demonstration being recorded, between
# the jobs that feed it; module state because the worker runs plain functions. One session at a time: a new
# demonstration replaces it, the stop press ends it.
_session: tuple[str, IncrementalSession] | None = None


def session_feed(key: str, t_s: Array, q_deg: Array, n_before: int, cfg: Config | None = None,
                 pattern: Pattern | None = None) -> float | None:
    """Feed the samples after the first ``n_before`` of demonstration ``key`` (the first call, with
    ``n_before`` 0, brings ``cfg`` and ``pattern``). Returns :attr:`IncrementalSession.next_look_s` (when
    the session wants the next samples), or None when the worker lost the session (restarted): then there is
    nothing to feed and the stop press processes the recording in one go."""
    global _session
    if n_before == 0:
        if cfg is None or pattern is None:
            raise ValueError("the first feed of a session brings its config and pattern")
        _session = (key, IncrementalSession(cfg, pattern))
        if process_mod._aside is not None:  # the copies' planner on the other core: warm by the first snapshot
            process_mod._aside.start()
    if _session is None or _session[0] != key or len(_session[1]) != n_before:
        return None
    _session[1].add(t_s, q_deg)
    return _session[1].next_look_s


def session_finish(key: str, rec: Recording, pattern: Pattern, cfg: Config) -> ProcessResult:
    """The stop press: the result of :func:`process.process` for ``rec``, from the session when it is this
    demonstration's with the same config and pattern, else computed from scratch. Ends the session."""
    global _session
    held, _session = _session, None
    if held is None or held[0] != key or held[1].cfg != cfg or held[1].pattern != pattern:
        return process(rec, pattern, cfg)
    return held[1].finish(rec)
