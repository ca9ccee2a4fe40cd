"""The simulated controller's motion task: what RAPID's SmartWeldMotion.mod does with each command.

Two mixins of :class:`smartweldd.sim.controller.SimController`, split from it by job: the upload
(``SwCmdUploadBegin`` / ``SwCmdMove`` / ``SwCmdUploadEnd``) and the motion commands (lead-through, EXECUTE with
its CalcJointT pre-check, HOME, and running the list). Their handler names are the ones
``protocol/behaviour.py`` DISPATCH gives the RAPID routines; each says which RAPID routine it mirrors.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from smartweldd.errors import InfeasibleError
from smartweldd.kinematics import RobotModel
from smartweldd.movelist import KINDS, Move, RobTarget
from smartweldd.pipeline.interpolate import solve_target
from smartweldd.protocol.behaviour import ControllerView, motion_error, refusal
from smartweldd.protocol.constants import (
    CRC_INIT,
    MAX_MOVES,
    MOVE_SPEED_MAX_MM_S,
    MOVE_SPEED_MIN_MM_S,
    AckStatus,
    Channel,
    ErrorCode,
    ExecStatus,
    MoveRole,
    ProgressPhase,
    crc16,
)
from smartweldd.protocol.messages import (
    Abort,
    ControllerError,
    ExecDone,
    Execute,
    Home,
    HomeDone,
    LeadThrough,
    Progress,
    UploadBegin,
    UploadEnd,
    UploadMove,
)
from smartweldd.sim.motion import MotionError, Trajectory, plan_joint_move, plan_move

if TYPE_CHECKING:
    from smartweldd.sim.controller import SimController


@dataclass
class _Motion:
    kind: str  # "list" | "home"
    moves: list[UploadMove]
    index: int
    traj: Trajectory | None = None
    t0: float = 0.0
    n_done: int = 0
    target_deg: NDArray[np.float64] | None = None


@dataclass
class _Upload:
    """An upload in progress (RAPID swUploading, swUpN, swUpSum)."""

    n: int
    moves: list[UploadMove]
    crc: int


class UploadHandlers:
    """RAPID SwCmdUploadBegin, SwCmdMove, SwCmdUploadEnd, SwMoveValid (SmartWeldMotion.mod)."""

    def _cmd_upload_begin(self: SimController, msg: UploadBegin, seq: int) -> None:
        # RAPID SwCmdUploadBegin: a new upload replaces the stored list
        self._program, self._upload = [], None
        if msg.n_moves > MAX_MOVES:
            self._error(ControllerError(ErrorCode.UPLOAD, -1, 0, float(msg.n_moves)))
            self._ack(Channel.COMMAND, msg.TYPE, seq, AckStatus.TOO_MANY, MAX_MOVES)
        elif msg.n_moves < 1:
            self._error(ControllerError(ErrorCode.UPLOAD))
            self._ack(Channel.COMMAND, msg.TYPE, seq, AckStatus.BAD_UPLOAD, 0)
        else:
            self._upload = _Upload(msg.n_moves, [], CRC_INIT)
        self._send_state()

    def _cmd_move(self: SimController, msg: UploadMove, seq: int) -> None:
        up = self._upload
        if up is None:
            return  # after a refusal the rest of that upload is ignored (RAPID SwCmdMove)
        if msg.index != len(up.moves) or msg.index >= up.n:
            self._upload_refused(AckStatus.BAD_UPLOAD, ErrorCode.UPLOAD, msg, seq)
        elif not self._move_valid(msg):
            self._upload_refused(AckStatus.BAD_MOVE, ErrorCode.BAD_MOVE, msg, seq)
        else:
            up.moves.append(msg)
            up.crc = crc16(self._peers[Channel.COMMAND].conn.last_received_payload, up.crc)

    def _upload_refused(self: SimController, status: AckStatus, code: ErrorCode, msg: UploadMove, seq: int) -> None:
        self._upload, self._program = None, []
        self._error(ControllerError(code, msg.index))
        self._ack(Channel.COMMAND, msg.TYPE, seq, status, msg.index)

    def _cmd_upload_end(self: SimController, msg: UploadEnd, seq: int) -> None:
        up, self._upload = self._upload, None
        if up is None:
            self._ack(Channel.COMMAND, msg.TYPE, seq, AckStatus.BAD_UPLOAD, 0)
        elif msg.n_moves != up.n or len(up.moves) != up.n or msg.checksum != up.crc:
            self._error(ControllerError(ErrorCode.UPLOAD, -1, 0, float(len(up.moves))))
            self._ack(Channel.COMMAND, msg.TYPE, seq, AckStatus.BAD_UPLOAD, 0)
        else:
            self._program = up.moves
            self._ack(Channel.COMMAND, msg.TYPE, seq, AckStatus.OK, len(self._program))
        self._send_state()

    def _move_valid(self: SimController, m: UploadMove) -> bool:
        """RAPID SwMoveValid: a speed in range and unit quaternions (1e-3); plus the injected refusal."""
        if self.faults.refuse_move is not None and m.index == self.faults.refuse_move:
            return False
        if not MOVE_SPEED_MIN_MM_S <= m.speed_mm_s <= MOVE_SPEED_MAX_MM_S:
            return False
        return all(rt is None or abs(float(np.linalg.norm(rt.quat_wxyz)) - 1.0) <= 1e-3
                   for rt in (m.target, m.via))


class MotionHandlers:
    """RAPID SwCmdLeadThrough, SwCmdExecute / SwRunList, SwCmdHome / SwGoHome, SwCmdAbortIdle."""

    def _cmd_lead_through(self: SimController, msg: LeadThrough, seq: int) -> None:
        if msg.on and not self.lead_through:
            self.active_tool = "torch"  # RAPID SwActivateTorch: the torch's load is what lead-through carries
        self.lead_through = msg.on
        self._ack(Channel.COMMAND, msg.TYPE, seq)
        self._send_state()

    def _view(self: SimController, from_index: int = 0) -> ControllerView:
        return ControllerView(self.lead_through, self.motors_on, len(self._program), from_index)

    def _cmd_execute(self: SimController, msg: Execute, seq: int) -> None:
        code = refusal(msg.TYPE, self._view(msg.from_index))
        if code is not None:
            self._refuse(Channel.COMMAND, code, msg.TYPE, seq)
            return
        self._ack(Channel.COMMAND, msg.TYPE, seq)
        self.arc.begin(msg)
        self.active_tool = "torch"
        self.log.move_end_q.clear()
        self.log.paths.clear()
        # RAPID runs CalcJointT over every target before the list moves; the motion task is busy (commands
        # wait, no heartbeat) but not yet executing. It takes a while for a long list: off the event loop.
        self._prechecking = True
        assert self._tg is not None
        self._tg.create_task(self._check_then_run(msg.from_index, list(self._program), self.q_deg.copy()),
                             name="sim-precheck")

    async def _check_then_run(self: SimController, from_index: int, program: list[UploadMove],
                              q_deg: NDArray[np.float64]) -> None:
        try:
            problem = await asyncio.to_thread(precheck, program, from_index, q_deg, self.model)
        finally:
            self._prechecking = False
        if self._abort is not None:  # an ABORT during the check: SwExit, EXEC_DONE(ABORTED, 0)
            self._abort = None
            done = ExecDone(ExecStatus.ABORTED, 0)
        elif problem is not None:  # CalcJointT raised before anything moved
            self._error(problem)
            done = ExecDone(ExecStatus.ERROR, 0)
        else:
            self._start_motion(_Motion("list", program, from_index))
            return
        self.log.exec_done.append(done)
        self._send(Channel.COMMAND, done)
        self._run_deferred()

    def _cmd_home(self: SimController, msg: Home, seq: int) -> None:
        code = refusal(msg.TYPE, self._view())
        if code is not None:
            self._refuse(Channel.COMMAND, code, msg.TYPE, seq)
            return
        home = np.asarray(self.cfg.robot.home_deg, dtype=float).copy()
        home[5] = 180.0 * msg.j6_sign
        self._ack(Channel.COMMAND, msg.TYPE, seq)
        self.active_tool = "torch"
        if self._home_fails():  # an injected ERRNO in MoveAbsJ (sim/faults.py)
            return
        self._start_motion(_Motion("home", [], 0, target_deg=home))

    def _cmd_abort_idle(self: SimController, msg: Abort, seq: int) -> None:
        self._ack(Channel.COMMAND, msg.TYPE, seq)  # read only when idle: nothing to stop

    def _start_motion(self: SimController, motion: _Motion) -> None:
        motion.t0 = self.t_sim
        self._motion = motion
        self._abort = None
        self._scenario_t0 = None  # the operator lets go: the program moves the arm now
        self._send_state()

    def _finish_motion(self: SimController, status: ExecStatus) -> None:
        m = self._motion
        assert m is not None
        self._motion = None
        if m.kind == "home":
            self._send(Channel.COMMAND, HomeDone(status, float(self.q_deg[5])))
        else:
            done = ExecDone(status, m.n_done)
            self.log.exec_done.append(done)
            self._send(Channel.COMMAND, done)
        self._send_state()
        self._run_deferred()

    def _run_deferred(self: SimController) -> None:
        deferred, self._deferred = self._deferred, []
        for msg, seq in deferred:  # what the daemon sent while the motion task was busy, in order
            if self._motion is None and Channel.COMMAND in self._peers:
                self._dispatch(Channel.COMMAND, msg, seq)
            elif self._motion is not None:
                self._deferred.append((msg, seq))

    def _plan(self: SimController, m: _Motion) -> Trajectory:
        if m.kind == "home":
            assert m.target_deg is not None
            return plan_joint_move(self.q_deg, m.target_deg, self.model,
                                   speed_mm_s=self.cfg.workspace.travel_speed_mm_s,
                                   joint_speed_deg_s=self.cfg.robot.joint_speed_max_deg_s)
        um = m.moves[m.index]
        move = Move(KINDS[int(um.code)], MoveRole(um.role).name.lower(), um.workpiece,  # type: ignore[arg-type]
                    RobTarget(um.target.pos_mm, um.target.quat_wxyz, um.target.conf), um.via)
        return plan_move(self.q_deg, move, m.index, self.model, speed_mm_s=um.speed_mm_s,
                         joint_speed_deg_s=self.cfg.robot.joint_speed_max_deg_s)

    def _advance_motion(self: SimController) -> None:
        m = self._motion
        assert m is not None
        if self._abort is not None:
            # RAPID SwTrapAbort -> SwExit: StopMove, ClearPath, ExitCycle (the move is left, never resumed);
            # the arm stays where it is and main reports EXEC_DONE / HOME_DONE (ABORTED)
            self._abort = None
            self.arc.stopped(self.t_sim)
            self._finish_motion(ExecStatus.ABORTED)
            return
        while True:
            if m.traj is None:
                if m.kind == "list":
                    # the weld process (sim/arc.py): the arc starts and ends at rest between moves
                    if m.index >= len(m.moves):
                        if self.arc.at_end(self, m):
                            self._finish_motion(ExecStatus.OK)
                        return
                    if not self.arc.before_move(self, m):
                        return
                try:
                    m.traj = self._plan(m)
                except MotionError as exc:
                    # on the path between targets that passed CalcJointT: nothing RAPID can catch, the
                    # controller stops the program with an event log message (50027, 50050, 50026)
                    self._program_stop(str(exc))
                    return
                if m.kind == "list":
                    self._send(Channel.COMMAND, Progress(m.index, ProgressPhase.STARTED, int(m.t0 * 1000) % (1 << 32)))
                    self.arc.move_started(self)
            t = self.t_sim - m.t0
            if t < m.traj.duration_s:
                self.q_deg = m.traj.at(t)
                if m.kind == "list":
                    self.arc.during_move(self, m)  # the arc lost: the robot stops here, the run ends
                return
            self.q_deg = m.traj.q_deg[-1].copy()
            if m.kind == "home":
                self._finish_motion(ExecStatus.OK)
                return
            m.t0 += m.traj.duration_s
            self._send(Channel.COMMAND, Progress(m.index, ProgressPhase.DONE, int(m.t0 * 1000) % (1 << 32)))
            self.log.moves_done.append(m.index)
            self.log.move_end_q[m.index] = self.q_deg.copy()
            if self.record_paths:
                self.log.paths[m.index] = m.traj
            m.n_done += 1
            m.index += 1
            m.traj = None


def precheck(program: list[UploadMove], from_index: int, q_deg: NDArray[np.float64],
             model: RobotModel) -> ControllerError | None:
    """What RAPID's CalcJointT loop over every target finds before the list moves (SwRunList): the first
    target out of reach or beyond a joint limit, as its ERROR frame. Pure (runs in a thread)."""
    lo, hi = np.asarray(model.lower_deg), np.asarray(model.upper_deg)
    for k in range(from_index, len(program)):
        um = program[k]
        for rt in (um.target, um.via):
            if rt is None:
                continue
            try:
                q = solve_target(RobTarget(rt.pos_mm, rt.quat_wxyz, rt.conf), q_deg, model, move_index=k,
                                 check_cfx=False)
            except InfeasibleError:
                return motion_error(ErrorCode.OUT_OF_REACH, k)
            if np.any((q < lo) | (q > hi)):
                return motion_error(ErrorCode.JOINT_LIMIT, k)
    return None
