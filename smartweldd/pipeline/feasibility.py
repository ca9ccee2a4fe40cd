"""Prove a move list executable before a robot moves: simulate the whole program in joint space. Pure numpy.

Issue 2 item 5. The program is walked from home the way the controller interpolates it
(smartweldd.pipeline.interpolate): MoveL/MoveC in Cartesian space with orientation interpolation, solved by
the batched warm-started :func:`smartweldd.kinematics.ik_path` at steps of at most 1 mm and 1 deg (one call
per run of consecutive Cartesian moves, never a Python loop per point); MoveJ in joint space to the IK
solution its confdata selects. Every problem is reported, each naming the move, the workpiece and the joint:

- ``joint_limit``: a joint leaves its configured range (the thesis lost 25-40 % of its failed runs to J6);
- ``unreachable``: IK does not converge (target out of reach, or a stretch of the path is);
- ``singular``: the Jacobian's smallest singular value drops below ``feas_min_manipulability``, or a joint
  jumps more than ``feas_max_joint_step_deg`` between two samples (a wrist flip the controller would refuse);
- ``workspace``: a target or via point lies outside the workspace box;
- ``speed``: the weld speed lies outside [weld_speed_min, weld_speed_max];
- ``conf``: the configuration reached at a MoveL/MoveC target differs from its confdata (ConfL would stop).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import Config
from smartweldd.errors import Infeasibility, InfeasibleError
from smartweldd.kinematics import IKResult, RobotModel, confdata, fk, ik, ik_path
from smartweldd.movelist import Move, MoveList
from smartweldd.pipeline.interpolate import (
    conf_matches,
    move_poses,
    movej_joints,
    pose_from_robtarget,
    solve_target,
    solve_targets,
)

Array = NDArray[np.float64]
#: for a MoveJ: maps the joints before the move to the IK seed (program building, before confdata exists)
SeedFn = Callable[[Array], Array]
#: points per batched IK call along a path; a branch hop within a block would show as a joint jump (flagged)
_IK_BLOCK = 48


class WalkCache:
    """Cartesian walks already simulated, handed explicitly to every :func:`simulate` of one processing.

    Planning simulates every workpiece on its own, and the final check walks the whole program again from
    home. A run of MoveL/MoveC through the same poses from the same start joints gives the same joints (the
    conf is only compared afterwards, in :func:`assess`), so the final check reuses the planner's walks
    instead of solving the same IK twice. "The same start joints": the final check solves each MoveJ target
    again from its confdata, which lands on the same IK root as the planner's seeded solve but not on the same
    bits (differences of 1e-5 deg, below the IK tolerance of 1e-4 deg), so a stored walk is reused when its
    start is within ``start_tol_deg`` of the new one. Two distinct IK roots lie degrees apart, never that
    close, so a different branch is never mistaken for this one.

    One cache per :func:`smartweldd.pipeline.process.process` call (it was a module-level dict before, which
    let a second call on the same recording skip its simulations and made benchmarks clear it by hand).
    """

    def __init__(self, start_tol_deg: float = 1e-3, max_runs: int = 256, *,
                 hints: WalkHints | None = None) -> None:
        self._runs: dict[tuple[object, ...], list[tuple[Array, IKResult]]] = {}
        #: per stored walk: its moves, samples per move and (move in the run, sample) of each MoveC via point:
        #: a hit then needs no poses interpolated, and the walk seeds a later program (:class:`WalkHints`)
        self._shape: dict[tuple[object, ...], tuple[tuple[Move, ...], tuple[int, ...],
                                                    tuple[tuple[int, int], ...]]] = {}
        self._tol = start_tol_deg
        self._max = max_runs
        self._size = 0
        #: walks of an earlier, similar program, used as IK seeds on a miss (None: every miss walks)
        self.hints = hints
        #: lookups answered from the cache, and walks solved (for the benchmark and the tests)
        self.hits = 0
        self.misses = 0
        #: of the walks solved, those solved from :attr:`hints` (the rest walked point after point)
        self.seeded = 0
        #: lookups answered by the walk of exactly the same run in :attr:`hints` (``WalkHints.exact``)
        self.carried = 0
        #: the seeded IK of each MoveJ target while a program is built: (model, target, seed) -> (joints, ok)
        self.movej: dict[tuple[object, bytes, bytes], tuple[Array, bool]] = {}

    @property
    def start_tol_deg(self) -> float:
        return self._tol

    def key(self, T_prev: Array, moves: Sequence[Move], model: RobotModel, step_mm: float,
            step_deg: float) -> tuple[object, ...]:
        return self._key(T_prev, moves, model, step_mm, step_deg)

    @staticmethod
    def _key(T_prev: Array, moves: Sequence[Move], model: RobotModel, step_mm: float,
             step_deg: float) -> tuple[object, ...]:
        geo = tuple((m.kind, m.target.pos_mm, m.target.quat_wxyz,
                     None if m.via is None else (m.via.pos_mm, m.via.quat_wxyz)) for m in moves)
        return (np.asarray(T_prev, dtype=float).tobytes(), model, step_mm, step_deg, geo)

    def get(self, q_start: Array, T_prev: Array, moves: Sequence[Move], model: RobotModel, step_mm: float,
            step_deg: float) -> IKResult | None:
        for q0, res in self._runs.get(self._key(T_prev, moves, model, step_mm, step_deg), ()):
            if float(np.max(np.abs(q0 - q_start))) <= self._tol:
                self.hits += 1
                return res
        self.misses += 1
        return None

    def peek(self, T_prev: Array, moves: Sequence[Move], model: RobotModel, step_mm: float,
             step_deg: float) -> IKResult | None:
        """The first walk stored for this geometry from any start (a prediction, not an answer)."""
        runs = self._runs.get(self._key(T_prev, moves, model, step_mm, step_deg))
        return runs[0][1] if runs else None

    def put(self, q_start: Array, T_prev: Array, moves: Sequence[Move], model: RobotModel, step_mm: float,
            step_deg: float, result: IKResult, counts: Sequence[int] | None = None,
            vias: Sequence[tuple[int, int]] = ()) -> None:
        """Store a walk; with ``counts`` (and the ``vias`` relative to the run's first move) also its shape,
        which only a run whose poses raised no problem has (:meth:`shape`)."""
        key = self._key(T_prev, moves, model, step_mm, step_deg)
        self._put(key, np.array(q_start, dtype=float), result)
        if counts is not None and key in self._runs:
            self._shape[key] = (tuple(moves), tuple(int(c) for c in counts), tuple(vias))

    def shape(self, T_prev: Array, moves: Sequence[Move], model: RobotModel, step_mm: float,
              step_deg: float) -> tuple[tuple[int, ...], tuple[tuple[int, int], ...]] | None:
        """(samples per move, vias) of a stored walk of this geometry, as its poses gave them."""
        got = self._shape.get(self._key(T_prev, moves, model, step_mm, step_deg))
        return None if got is None else got[1:]

    def _put(self, key: tuple[object, ...], q_start: Array, result: IKResult) -> None:
        if self._size >= self._max:  # bounded: drop the oldest run
            oldest = next(iter(self._runs))
            self._size -= len(self._runs.pop(oldest))
            self._shape.pop(oldest, None)
        self._runs.setdefault(key, []).append((q_start, result))
        self._size += 1

    def absorb(self, other: WalkCache) -> None:
        """Add ``other``'s walks after ours, in the order it stored them, and its counts.

        The planner plans each workpiece with a cache of its own and joins them in pattern order for the final
        check, so that a workpiece planned in another process (:func:`planning.plan_program`'s ``aside``)
        leaves the same cache as one planned here."""
        for key, runs in other._runs.items():
            for q0, res in runs:
                self._put(key, q0, res)
            if key in other._shape and key in self._runs:
                self._shape[key] = other._shape[key]
        self.hits += other.hits
        self.misses += other.misses
        self.seeded += other.seeded
        self.carried += other.carried
        self.movej.update(other.movej)

    def clean_walks(self) -> dict[tuple[object, ...], tuple[tuple[Move, ...], Array, IKResult, tuple[int, ...],
                                                            tuple[tuple[int, int], ...]]]:
        """Every walk stored with its shape (its poses raised no problem), the first from each start, by key:
        :attr:`WalkHints.exact`."""
        return {key: (self._shape[key][0], runs[0][0], runs[0][1], *self._shape[key][1:]) for key, runs in
                self._runs.items() if key in self._shape}

    def walks(self) -> list[tuple[tuple[Move, ...], tuple[int, ...], Array]]:
        """(moves, samples per move, joints) of every walk stored with its counts, the first from each start."""
        return [(*self._shape[key][:2], runs[0][1].q_deg) for key, runs in self._runs.items()
                if key in self._shape]


@dataclass(frozen=True, eq=False)  # compared by identity: it holds arrays
class WalkHints:
    """The walks of an earlier program, as IK seeds for the walks of a similar one (issue 10).

    During a long demonstration the pipeline worker plans the seam at every dwell; the seam at the end dwell
    differs from the one planned 30 s earlier by its new tail and, in the settled part, by a few mm and
    degrees at most (statistics of the whole recording move a little). Its walks are then solved in one batch
    from the earlier joints of the matching moves instead of point after point (the walk was most of the
    planning). A seeded walk is used only when it is clean: every point converged, no joint steps more than
    ``max_step_deg`` between samples nor more than ``2 x`` what its seeds step (+2 deg; a branch change is
    tens of degrees), and no manipulability below ``min_manipulability``. Then it is the sequential walk's
    root at every point, to the IK tolerance (1e-4 mm / 1e-4 deg), not bit for bit; anything else, and every
    walk with a problem, is walked point after point as without hints, so every problem the check reports
    comes from the sequential walk.
    """

    walks: tuple[tuple[tuple[Move, ...], tuple[int, ...], Array], ...]
    max_step_deg: float = 2.5
    #: the earlier program's clean walks by their :class:`WalkCache` key (start pose, moves, steps): a run of
    #: exactly those moves from that pose and (to ``WalkCache``'s start tolerance) the same joints takes it as
    #: it is, as a walk stored earlier in the same processing is taken. A long recording's settled part is the
    #: same seam bit for bit from one snapshot to the next (:mod:`smartweldd.pipeline.blocks`), so most of its
    #: runs are (key -> (moves, start joints, walk, samples per move, vias))
    exact: Mapping[tuple[object, ...], tuple[tuple[Move, ...], Array, IKResult, tuple[int, ...],
                                             tuple[tuple[int, int], ...]]] = field(default_factory=dict)
    #: the earlier program's seeded IK of its MoveJ targets (:attr:`WalkCache.movej`), answers for exactly
    #: the same questions
    movej: Mapping[tuple[object, bytes, bytes], tuple[Array, bool]] = field(default_factory=dict)
    #: the program's confdata is read with this tolerance at a quadrant edge (``program.with_conf``): its
    #: walks are known to the IK tolerance only. Empty hints plan a program exactly as seeded hints would
    #: read it, with every walk sequential (:func:`process.process` of a long recording)
    conf_edge_deg: float = 1e-3
    min_manipulability: float = 0.04
    #: two moves match when of one kind with targets this close (mm, deg)
    match_mm: float = 5.0
    match_deg: float = 20.0

    def __post_init__(self) -> None:
        # each walk's moves as arrays, so that matching a run against every walk is a few array operations
        # (a 10 min recording has 50-60 walks of 10-20 moves, and every run of the next program is matched)
        object.__setattr__(self, "_arrays", [_move_arrays(w[0]) for w in self.walks])

    @staticmethod
    def of(cache: WalkCache, **kw: float) -> WalkHints:
        return WalkHints(tuple(cache.walks()), exact=cache.clean_walks(), movej=dict(cache.movej), **kw)

    def for_workpiece(self, workpiece: int) -> WalkHints:
        """Only the walks of one workpiece (what its planning can use; a smaller job for the aside process)."""
        return replace(self, walks=tuple(w for w in self.walks if w[0] and w[0][0].workpiece == workpiece),
                       exact={k: v for k, v in self.exact.items() if v[0] and v[0][0].workpiece == workpiece})

    def exact_walk(self, q_start: Array, key: tuple[object, ...],
                   tol_deg: float) -> tuple[IKResult, tuple[int, ...], tuple[tuple[int, int], ...]] | None:
        """The earlier program's walk of exactly this run (``key``) from joints within ``tol_deg`` of
        ``q_start``: (walk, samples per move, vias relative to the run), or None."""
        got = self.exact.get(key)
        if got is None or float(np.max(np.abs(got[1] - q_start))) > tol_deg:
            return None
        return got[2], got[3], got[4]

    def _matching(self, a: tuple[Array, Array, Array], b: tuple[Array, Array, Array]) -> int:
        """How many moves from the start of ``a`` and ``b`` (arrays of :func:`_move_arrays`) match."""
        n = min(len(a[0]), len(b[0]))
        ka, pa, qa = (x[:n] for x in a)
        kb, pb, qb = (x[:n] for x in b)
        ang = np.degrees(2 * np.arccos(np.minimum(1.0, np.abs(np.sum(qa * qb, axis=1)))))
        same = (ka == kb) & (np.linalg.norm(pa - pb, axis=1) <= self.match_mm) & (ang <= self.match_deg)
        return n if same.all() else int(np.argmin(same))

    def seeds(self, moves: Sequence[Move], counts: Sequence[int]) -> Array | None:
        """Seeds (N, 6) for the poses of ``moves`` (``counts`` per move), NaN where no hint matches; None when
        nothing does. The hint walk matching the most moves at the start and end of the run is taken (a new
        tail, or a new head for a workpiece welded backwards), move for move, resampled along each move."""
        new = _move_arrays(moves)
        rev = (new[0][::-1], new[1][::-1], new[2][::-1])
        best: tuple[int, int, int] = (0, 0, -1)
        arrays: list[tuple[Array, Array, Array]] = self._arrays  # type: ignore[attr-defined]
        for w, old in enumerate(arrays):
            n = min(len(old[0]), len(moves))
            p = self._matching(new, old)
            s = 0 if p == n else min(self._matching(rev, (old[0][::-1], old[1][::-1], old[2][::-1])), n - p)
            if p + s > best[0] + best[1]:
                best = (p, s, w)
                if p + s == len(moves):
                    break
        p, s, w = best
        if w < 0:
            return None
        old_moves, oc, oq = self.walks[w]
        o_start = np.concatenate([[0], np.cumsum(oc)])
        n_start = np.concatenate([[0], np.cumsum(counts)])
        out = np.full((int(n_start[-1]), 6), np.nan)
        pairs = [(k, k) for k in range(p)] + [(len(moves) - 1 - k, len(old_moves) - 1 - k) for k in range(s)]
        for kn, ko in pairs:
            cn, co = int(counts[kn]), int(oc[ko])
            qo = oq[o_start[ko]:o_start[ko] + co]
            # the same fraction along the move: sample i of cn ends at (i + 1) / cn
            f_new = np.arange(1, cn + 1) / cn
            f_old = np.arange(1, co + 1) / co
            for j in range(6):
                out[n_start[kn]:n_start[kn] + cn, j] = np.interp(f_new, f_old, qo[:, j])
        return out


@dataclass(frozen=True)
class Simulation:
    """The joint trajectory of a program: sample 0 is home (move_index -1), then every move's samples."""

    q_deg: Array
    move_index: NDArray[np.int64]
    ok: NDArray[np.bool_]
    manipulability: Array
    #: joints at each move's target (n_moves, 6)
    target_q_deg: Array
    #: joints at each MoveC's via point
    via_q_deg: dict[int, Array]
    #: MoveJ targets with no IK solution at all
    problems: list[Infeasibility]


def simulate(moves: Sequence[Move], home_deg: Sequence[float], model: RobotModel, *, step_mm: float = 1.0,
             step_deg: float = 1.0, movej_seed: Mapping[int, SeedFn] | None = None,
             cache: WalkCache | None = None) -> Simulation:
    """Walk ``moves`` from ``home_deg`` as the controller would.

    A MoveJ goes to :func:`solve_target` of its robtarget (honouring the conf) seeded with the joints before
    it, unless ``movej_seed`` holds a seed function for its index: then plain IK from that seed decides the
    branch (used while the program is built, before confdata exists). ``cache`` holds walks simulated
    earlier in the same processing (planning, then the final check); None simulates everything.
    """
    home = np.asarray(home_deg, dtype=float)
    qs: list[Array] = [home[None]]
    idx: list[NDArray[np.int64]] = [np.array([-1])]
    oks: list[NDArray[np.bool_]] = [np.array([True])]
    man: list[Array] = [np.array([np.inf])]
    target_q = np.zeros((len(moves), 6))
    via_q: dict[int, Array] = {}
    problems: list[Infeasibility] = []
    q_prev = home
    T_prev = fk(home, model)
    presolved = {} if cache is None else _presolve_movej(moves, home, T_prev, model, step_mm, step_deg, cache,
                                                          movej_seed)
    i = 0
    n = len(moves)
    while i < n:
        m = moves[i]
        if m.kind == "MoveJ":
            T = pose_from_robtarget(m.target)
            q_to = _movej_target(i, m, T, q_prev, model, None if movej_seed is None else movej_seed.get(i),
                                 presolved.get(i), problems, cache)
            qj = movej_joints(q_prev, q_to, step_deg)
            qs.append(qj)
            idx.append(np.full(len(qj), i))
            oks.append(np.ones(len(qj), dtype=bool))
            man.append(np.full(len(qj), np.inf))  # joint interpolation has no Cartesian singularity
            target_q[i] = q_to
            q_prev, T_prev = q_to, T
            i += 1
            continue
        # a run of consecutive Cartesian moves: one batched IK walk
        j = i
        while j < n and moves[j].kind != "MoveJ":
            j += 1
        cached, shape = (None, None) if cache is None else \
            _stored(cache, q_prev, T_prev, moves[i:j], model, step_mm, step_deg)
        if cached is not None and shape is not None:
            # a stored walk: its poses gave these counts and vias (the same start pose and moves), and no
            # problem, so they need not be interpolated again (half of a final check's time)
            r = cached
            counts = list(shape[0])
            vias = [(i + k, n) for k, n in shape[1]]
            T_start = pose_from_robtarget(moves[j - 1].target)
        else:
            n_problems = len(problems)
            poses, counts, vias, T_start = _run_poses(moves, i, j, T_prev, step_mm, step_deg, problems)
            walk = cached
            if walk is None and cache is not None and cache.hints is not None:
                seeds = cache.hints.seeds(moves[i:j], counts)
                walk = None if seeds is None else seeded_walk(np.concatenate(poses), q_prev, seeds, model,
                                                              cache.hints)
                cache.seeded += walk is not None
            r = walk if walk is not None else ik_path(np.concatenate(poses), q_prev, model, block=_IK_BLOCK)
            if cached is None and cache is not None:
                clean = len(problems) == n_problems
                cache.put(q_prev, T_prev, moves[i:j], model, step_mm, step_deg, r, counts if clean else None,
                          [(k - i, n) for k, n in vias])
        qs.append(r.q_deg)
        idx.append(np.repeat(np.arange(i, j), counts))
        oks.append(r.ok)
        man.append(r.manipulability)
        ends = np.cumsum(counts) - 1
        target_q[i:j] = r.q_deg[ends]
        for mi, k in vias:
            via_q[mi] = r.q_deg[k]
        q_prev, T_prev = r.q_deg[-1], T_start
        i = j
    return Simulation(np.concatenate(qs), np.concatenate(idx), np.concatenate(oks), np.concatenate(man),
                      target_q, via_q, problems)


def _stored(cache: WalkCache, q_prev: Array, T_prev: Array, moves: Sequence[Move], model: RobotModel,
            step_mm: float, step_deg: float,
            ) -> tuple[IKResult | None, tuple[tuple[int, ...], tuple[tuple[int, int], ...]] | None]:
    """The walk of this run stored in ``cache``, and its shape (None: a walk with problems, whose poses must be
    interpolated again); else the same run in the program the hints come from: its walk and shape, taken as a
    walk stored earlier in this processing would be (and now stored here, for the final check); else (None,
    None)."""
    cached = cache.get(q_prev, T_prev, moves, model, step_mm, step_deg)
    if cached is not None:
        return cached, cache.shape(T_prev, moves, model, step_mm, step_deg)
    if cache.hints is None or not cache.hints.exact:
        return None, None
    got = cache.hints.exact_walk(q_prev, cache.key(T_prev, moves, model, step_mm, step_deg), cache.start_tol_deg)
    if got is None:
        return None, None
    cache.put(q_prev, T_prev, moves, model, step_mm, step_deg, got[0], got[1], got[2])
    cache.carried += 1
    return got[0], (got[1], got[2])


_KINDS = {"MoveL": 1, "MoveC": 2, "MoveJ": 3}


def _move_arrays(moves: Sequence[Move]) -> tuple[Array, Array, Array]:
    """(kind and workpiece as one number, target positions, target quaternions) of ``moves``."""
    kind = np.array([_KINDS.get(m.kind, 0) + 10 * m.workpiece for m in moves], dtype=float)
    pos = np.array([m.target.pos_mm for m in moves], dtype=float).reshape(-1, 3)
    quat = np.array([m.target.quat_wxyz for m in moves], dtype=float).reshape(-1, 4)
    return kind, pos, quat


def seeded_walk(P: Array, q_start: Array, seeds: Array, model: RobotModel, hints: WalkHints) -> IKResult | None:
    """The walk along poses ``P`` from ``q_start`` with ``seeds`` (NaN rows: none), stretch by stretch: a
    seeded one in one batched IK, its seeds moved by their offset from the joints before it (the earlier
    program may have started on another J6 branch, and a changed heading offset turns J6 by a few degrees all
    along), an unseeded one walked from the point before it; None unless clean (see :class:`WalkHints`)."""
    n = len(P)
    known = ~np.isnan(seeds[:, 0])
    q = np.empty((n, 6))
    ok = np.empty(n, dtype=bool)
    pe, re, sg = np.empty(n), np.empty(n), np.empty(n)
    ref = np.empty((n, 6))  # what each point was seeded from (a walked one: itself)
    cuts = np.flatnonzero(np.diff(known.astype(np.int8))) + 1
    for a, b in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [n]]), strict=True):
        before = q[a - 1] if a else q_start
        if known[a]:
            sd = seeds[a:b] + (before - seeds[a])
            r = ik(P[a:b], sd, model)
            ref[a:b] = sd
        else:
            r = ik_path(P[a:b], before, model, block=_IK_BLOCK)
            ref[a:b] = r.q_deg
        q[a:b], ok[a:b], pe[a:b], re[a:b], sg[a:b] = r.q_deg, r.ok, r.pos_err_mm, r.rot_err_deg, r.manipulability
        if not r.ok.all():
            return None
    if float(sg.min()) < hints.min_manipulability:
        return None
    step = np.abs(np.diff(np.vstack([q_start[None], q]), axis=0)).max(axis=1)
    seed_step = np.abs(np.diff(np.vstack([q_start[None], ref]), axis=0)).max(axis=1)
    if float(step.max()) > hints.max_step_deg or np.any(step > 2.0 * seed_step + 2.0):
        return None
    return IKResult(q, ok, pe, re, sg)


def _movej_target(i: int, m: Move, T: Array, q_prev: Array, model: RobotModel, seed_fn: SeedFn | None,
                  pre: tuple[Array, Array | InfeasibleError] | None, problems: list[Infeasibility],
                  cache: WalkCache | None = None) -> Array:
    """The joints MoveJ ``i`` goes to; a target it cannot reach adds its problem (and the joints stay put)."""
    if seed_fn is not None:
        q, ok = _seeded_ik(T, seed_fn(q_prev), model, cache)
        if not ok:
            problems.append(Infeasibility("unreachable", i, workpiece=m.workpiece,
                                          detail=f"MoveJ target {_fmt(m.target.pos_mm)} mm"))
        return q
    try:
        if pre is not None and np.array_equal(pre[0], q_prev):
            if isinstance(pre[1], InfeasibleError):
                raise pre[1]
            return pre[1]  # solved in the batch from exactly these joints
        return solve_target(m.target, q_prev, model, move_index=i)
    except InfeasibleError as exc:
        for p in exc.problems:
            p.workpiece = m.workpiece
        problems.extend(exc.problems)
        return q_prev


def _seeded_ik(T: Array, seed: Array, model: RobotModel, cache: WalkCache | None) -> tuple[Array, bool]:
    """IK of a MoveJ target from a seed (the program being built): a pure function of the target, the seed
    and the model, so an answer the cache, or the program its hints come from, holds for exactly those
    inputs is that answer bit for bit (a long recording's settled part asks the same questions at every
    snapshot, :attr:`WalkHints.movej`)."""
    key = (model, np.asarray(T, dtype=float).tobytes(), np.asarray(seed, dtype=float).tobytes())
    got = None if cache is None else cache.movej.get(key)
    if got is None and cache is not None and cache.hints is not None:
        got = cache.hints.movej.get(key)
    if got is None:
        r = ik(T, seed, model, iters=60)
        got = (r.q_deg, bool(r.ok[0]))
    if cache is not None:
        cache.movej[key] = got
    return got


def _run_poses(moves: Sequence[Move], i: int, j: int, T_prev: Array, step_mm: float, step_deg: float,
               problems: list[Infeasibility]) -> tuple[list[Array], list[int], list[tuple[int, int]], Array]:
    """The interpolated poses of the Cartesian moves ``i..j-1`` from ``T_prev``: (poses per move, their counts,
    (move, sample) of each MoveC via point, the pose at the end)."""
    poses: list[Array] = []
    counts: list[int] = []
    vias: list[tuple[int, int]] = []
    T_start = T_prev
    for k in range(i, j):
        try:
            P = move_poses(T_start, moves[k], step_mm, step_deg)
        except ValueError as exc:  # a MoveC whose start, via and end define no circle
            problems.append(Infeasibility("unreachable", k, workpiece=moves[k].workpiece, detail=str(exc)))
            P = pose_from_robtarget(moves[k].target)[None]
        via = moves[k].via
        if via is not None:
            d = np.linalg.norm(P[:, :3, 3] - np.asarray(via.pos_mm), axis=1)
            vias.append((k, sum(counts) + int(np.argmin(d))))
        poses.append(P)
        counts.append(len(P))
        T_start = pose_from_robtarget(moves[k].target)
    return poses, counts, vias, T_start


def _presolve_movej(moves: Sequence[Move], home: Array, T_home: Array, model: RobotModel, step_mm: float,
                    step_deg: float, cache: WalkCache,
                    movej_seed: Mapping[int, SeedFn] | None) -> dict[int, tuple[Array, Array | InfeasibleError]]:
    """Every MoveJ target solved in one batched IK, from the joints the walk is predicted to reach before it.

    A program's MoveJs are solved one after the other (each from the joints the previous walk ended on), and
    each solve is a small batched IK whose cost is mostly per call. When the planner has simulated the walks
    already (``cache``), the joints before each MoveJ are known in advance: home, or the end of the stored
    walk before it. :func:`simulate` uses an answer from here only when the joints it actually reached are
    exactly the predicted ones, so the result is the one the sequential solve would give.
    Returns move index -> (predicted joints before it, solution or the InfeasibleError of its solve).
    """
    pred: list[tuple[int, Array]] = []
    q_prev: Array | None = home  # None: not predictable (after a MoveJ, or after a walk not simulated yet)
    T_prev = T_home
    i, n = 0, len(moves)
    while i < n:
        m = moves[i]
        if m.kind == "MoveJ":
            if q_prev is not None and (movej_seed is None or i not in movej_seed):
                pred.append((i, q_prev))
            q_prev = None  # the joints after a MoveJ are its own solution, not known here
            T_prev = pose_from_robtarget(m.target)
            i += 1
            continue
        j = i
        while j < n and moves[j].kind != "MoveJ":
            j += 1
        walk = cache.peek(T_prev, moves[i:j], model, step_mm, step_deg)
        q_prev = None if walk is None else walk.q_deg[-1]
        T_prev = pose_from_robtarget(moves[j - 1].target)
        i = j
    if not pred:
        return {}
    sols = solve_targets([moves[k].target for k, _ in pred], np.stack([q for _, q in pred]), model,
                         move_indices=[k for k, _ in pred])
    return {k: (q, sol) for (k, q), sol in zip(pred, sols, strict=True)}


@dataclass(frozen=True)
class FeasibilityReport:
    """Outcome of :func:`check_program`. ``ok`` is True when ``problems`` is empty."""

    ok: bool
    problems: tuple[Infeasibility, ...]
    #: (M, 6) deg, sample 0 is home
    joint_trajectory_deg: Array
    #: (M,) index of the move each sample belongs to (-1: home)
    move_index: NDArray[np.int64]
    #: (min, max) of J6 over the whole program, deg
    j6_range_deg: tuple[float, float]
    #: workpiece -> (min, max) of J6 over its moves
    j6_range_by_workpiece: dict[int, tuple[float, float]] = field(default_factory=dict)
    target_q_deg: Array = field(default_factory=lambda: np.zeros((0, 6)))
    via_q_deg: dict[int, Array] = field(default_factory=dict)
    min_manipulability: float = float("inf")

    def summary(self) -> str:
        lo, hi = self.j6_range_deg
        head = "feasible" if self.ok else f"INFEASIBLE ({len(self.problems)} problem(s))"
        return f"{head}; J6 {lo:.0f}..{hi:.0f} deg; {len(self.move_index)} samples"


def _fmt(p: Sequence[float]) -> str:
    return "[" + ", ".join(f"{x:.1f}" for x in p) + "]"


def _workspace_problems(ml: MoveList, cfg: Config) -> list[Infeasibility]:
    ws = cfg.workspace
    box = (ws.x_mm, ws.y_mm, ws.z_mm)
    out = []
    for i, m in enumerate(ml.moves):
        for name, t in (("target", m.target), ("via", m.via)):
            if t is None:
                continue
            for axis, (v, (lo, hi)) in enumerate(zip(t.pos_mm, box, strict=True)):
                if not lo <= v <= hi:
                    out.append(Infeasibility("workspace", i, workpiece=m.workpiece,
                                             detail=f"{name} {'xyz'[axis]} = {v:.1f} mm outside "
                                                    f"[{lo:.0f}, {hi:.0f}] mm"))
    return out


def assess(ml: MoveList, sim: Simulation, cfg: Config, model: RobotModel, *,
           check_conf: bool = True) -> FeasibilityReport:
    """A simulation of ``ml`` -> report: every limit, reach, singularity, box, speed and conf problem."""
    problems: list[Infeasibility] = list(sim.problems)
    ws = cfg.workspace
    if not ws.weld_speed_min_mm_s <= ml.speed_mm_s <= ws.weld_speed_max_mm_s:
        problems.append(Infeasibility("speed", -1, detail=f"weld speed {ml.speed_mm_s:.2f} mm/s outside "
                                      f"[{ws.weld_speed_min_mm_s}, {ws.weld_speed_max_mm_s}] mm/s"))
    problems.extend(_workspace_problems(ml, cfg))
    q, mi = sim.q_deg, sim.move_index
    # per sample, through per-move arrays (a Python loop over the samples cost 30 ms of a 10 min program's
    # check); the home samples (move -1) index the extra last entry
    at = np.where(mi >= 0, mi, len(ml.moves))
    wp_of = np.array([m.workpiece for m in ml.moves] + [0], dtype=np.int64)[at]
    cart = np.array([m.kind != "MoveJ" for m in ml.moves] + [False], dtype=bool)[at]
    lo = np.asarray(model.lower_deg)
    hi = np.asarray(model.upper_deg)
    # joint limits: one problem per (move, joint), with the worst value, in move order
    bad = (q < lo - 1e-6) | (q > hi + 1e-6)
    for k in sorted(set(mi[np.any(bad, axis=1)].tolist())):  # not np.unique: it imports numpy.ma
        for j in np.flatnonzero(np.any(bad[mi == k], axis=0)).tolist():
            sel = np.flatnonzero((mi == k) & bad[:, j])
            vals = q[sel, j]
            worst = float(vals[np.argmax(np.maximum(vals - hi[j], lo[j] - vals))])
            problems.append(Infeasibility("joint_limit", int(k), joint=j + 1, value_deg=worst,
                                          limit_deg=(float(lo[j]), float(hi[j])),
                                          workpiece=int(wp_of[sel[0]]) or None,
                                          detail="the home position" if k < 0 else ""))
    # unreachable and singular stretches, per move
    step = np.zeros(len(q))
    if len(q) > 1:
        step[1:] = np.max(np.abs(np.diff(q, axis=0)), axis=1)
    jump = cart & (step > cfg.pipeline.feas_max_joint_step_deg)
    sing = cart & (sim.manipulability < cfg.pipeline.feas_min_manipulability)
    unreach = cart & ~sim.ok
    for kind, mask, what in (("unreachable", unreach, "IK did not converge"),
                             ("singular", sing, "near-singular"), ("singular", jump, "joint jump")):
        for k in sorted(set(mi[mask].tolist())):
            sel = np.flatnonzero((mi == k) & mask)
            m = ml.moves[k]
            if what == "joint jump":
                j = int(np.argmax(np.abs(q[sel[0]] - q[sel[0] - 1])))
                problems.append(Infeasibility(kind, int(k), joint=j + 1, workpiece=m.workpiece,
                                              detail=f"J{j + 1} jumps {step[sel[0]]:.1f} deg in one step "
                                                     "(wrist flip or singularity)"))
            elif what == "near-singular":
                problems.append(Infeasibility(kind, int(k), workpiece=m.workpiece,
                                              detail=f"{what}: manipulability "
                                                     f"{float(np.min(sim.manipulability[sel])):.4f} over "
                                                     f"{len(sel)} sample(s)"))
            else:
                problems.append(Infeasibility(kind, int(k), workpiece=m.workpiece,
                                              detail=f"{what} on {len(sel)} sample(s), target "
                                                     f"{_fmt(m.target.pos_mm)} mm"))
    if check_conf and len(ml.moves):
        reached = confdata(sim.target_q_deg, model)
        for k, m in enumerate(ml.moves):
            if m.kind == "MoveJ":
                continue
            if not conf_matches(sim.target_q_deg[k], m.target.conf):
                problems.append(Infeasibility("conf", k, workpiece=m.workpiece,
                                              detail=f"reached conf {reached[k].tolist()} but the target "
                                                     f"says {list(m.target.conf)}"))
    j6 = q[:, 5]
    by_wp: dict[int, tuple[float, float]] = {}
    for w in sorted(set(wp_of.tolist()) - {0}):
        sel = wp_of == w
        by_wp[w] = (float(j6[sel].min()), float(j6[sel].max()))
    finite = sim.manipulability[np.isfinite(sim.manipulability)]
    return FeasibilityReport(
        ok=not problems, problems=tuple(problems), joint_trajectory_deg=q, move_index=mi,
        j6_range_deg=(float(j6.min()), float(j6.max())), j6_range_by_workpiece=by_wp,
        target_q_deg=sim.target_q_deg, via_q_deg=sim.via_q_deg,
        min_manipulability=float(finite.min()) if finite.size else float("inf"))


def check_program(movelist: MoveList, cfg: Config, model: RobotModel | None = None, *,
                  check_conf: bool = True, cache: WalkCache | None = None) -> FeasibilityReport:
    """Simulate the whole program from home and report every problem (issue 2 item 5).

    ``cache``: the walks the planner simulated for this move list (see :class:`WalkCache`).
    """
    model = cfg.robot.model() if model is None else model
    sim = simulate(movelist.moves, movelist.home_joints_deg, model, step_mm=cfg.pipeline.feas_step_mm,
                   step_deg=cfg.pipeline.feas_step_deg, cache=cache)
    return assess(movelist, sim, cfg, model, check_conf=check_conf)


def require_feasible(report: FeasibilityReport) -> FeasibilityReport:
    """Raise InfeasibleError (exit code 3) listing every problem, or return the report."""
    if not report.ok:
        raise InfeasibleError(list(report.problems))
    return report
