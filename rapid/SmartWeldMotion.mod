MODULE SmartWeldMotion
  ! The motion task (T_ROB1): serves the COMMAND channel (docs/protocol.md, "controller behaviour"). It
  ! switches lead-through for the daemon (its one owner), stores an uploaded move list (up to SW_MAX_MOVES
  ! moves: code, speed, zone, target, circle point), runs it with TriggL / TriggC / TriggJ and the torch tool,
  ! reporting PROGRESS when the robot reaches each move and EXEC_DONE at the end, and homes with J6 at -180
  ! or +180 deg (thesis 3.1).
  !
  ! While the robot moves this task is inside a move instruction and cannot read its socket, so ABORT comes
  ! through the background task, and so does the news that the daemon's link is gone (peer silent, socket
  ! closed): the background task increments the PERS swAbortCount, and the IPers TRAP below stops the robot
  ! on its path, clears the path and LEAVES the move with ExitCycle, never returning into it (ROS-Industrial
  ! abb_driver rapid/ROS_motion.mod does the same in abort_trajectory). main then reports EXEC_DONE(ABORTED)
  ! or, if the link is gone, closes the socket and accepts again.
  !
  ! Errors RAPID can catch (CalcJointT on every target before the list moves: ERR_ROBLIMIT,
  ! ERR_OUTSIDE_REACH) are REPORTED: ERROR(code, move), then EXEC_DONE(ERROR) or HOME_DONE(ERROR); the program
  ! keeps serving. Stops it cannot catch (protective stop, collision, a singularity or a joint limit in the
  ! middle of a path) stop this task: the background task then reports program_running 0 in STATE, which
  ! the daemon treats as a fault.

  ! -- the move list (RAPID arrays are 1-based: move index k is element k + 1)
  VAR robtarget swTgt{SW_MAX_MOVES};
  VAR robtarget swVia{SW_MAX_MOVES};
  VAR num swCode{SW_MAX_MOVES};
  VAR num swSpeed{SW_MAX_MOVES};
  VAR num swZoneMm{SW_MAX_MOVES};
  VAR num swNMoves := 0;
  ! -- the weld data of each move (MOVE arc, job, wire_feed_m_min, voltage_v) and its workpiece
  VAR bool swArc{SW_MAX_MOVES};
  VAR num swJob{SW_MAX_MOVES};
  VAR num swWire{SW_MAX_MOVES};
  VAR num swVolt{SW_MAX_MOVES};
  VAR num swWp{SW_MAX_MOVES};
  ! -- the upload in progress
  VAR bool swUploading := FALSE;
  VAR num swUpN := 0;
  VAR num swUpNext := 0;
  VAR num swUpSum := 0;
  ! -- execution: what runs (0 nothing, 1 a list, 2 homing), the move the program pointer is on, the moves
  ! the robot has started and finished (counted by the trigger TRAPs), and an ExitCycle to report
  CONST num SW_KIND_LIST := 1;
  CONST num SW_KIND_HOME := 2;
  VAR num swMotionKind := 0;
  VAR num swCurMove := -1;
  VAR num swNDone := 0;
  VAR num swStartIdx := 0;
  VAR num swDoneIdx := 0;
  VAR bool swExitPending := FALSE;
  VAR num swExitReason := 0;
  VAR jointtarget swJt;
  VAR intnum swIntAbort;
  VAR intnum swIntTick;
  VAR intnum swIntStarted;
  VAR intnum swIntDone;
  VAR triggdata swTgStarted;
  VAR triggdata swTgDone;
  ! the TRAPs build their frames here: a TRAP may run between a SwPack* into swTx and its SwSend
  VAR rawbytes swTxTrap;
  VAR num swLtErrno := 0;
  ! -- the weld process of the running list (EXECUTE process and schedule in s), the arc, and the weld
  ! signals (AliasIO from the names in SmartWeldConfig.sys; docs/welding.md)
  VAR num swProcess := 0;
  VAR num swPreflowS := 0;
  VAR num swArcTimeoutS := 1;
  VAR num swCraterS := 0;
  VAR num swBurnbackS := 0;
  VAR num swPostflowS := 0;
  VAR bool swArcLit := FALSE;
  VAR bool swArcLate := FALSE;
  ! where the running move started (CRobT in SwTrapStarted): an arc fault says how far along it stopped
  VAR pos swMoveStart;
  VAR intnum swIntArcLost;
  VAR errnum ERR_SW_ARC := -1;
  VAR bool swArcBooked := FALSE;
  VAR bool swHaveWeld := FALSE;
  VAR signaldo swDoTorch;
  VAR signaldo swDoGas;
  VAR signalgo swGoJob;
  VAR signalao swAoWire;
  VAR signalao swAoVolt;
  VAR signaldi swDiArcOk;
  ! swExitReason of an arc lost mid-seam (the AbortReason values are below 100)
  CONST num SW_EXIT_ARC_LOST := 101;

  PROC main()
    SwMotionInit;
    IF swExitPending SwAfterExit;
    WHILE TRUE DO
      IF NOT swUp SwLinkAccept SW_CMD_PORT, SW_CHAN_COMMAND, SW_MAX_MOVES;
      IF swUp SwCommandSession;
    ENDWHILE
  ENDPROC

  ! Runs at every start of main, also after ExitCycle (which keeps every variable, the socket and the
  ! stored list: ABB's ExitCycle description).
  PROC SwMotionInit()
    SwLinkInit;
    ! MoveJ honours each target's confdata: that is how the J6 branch planned by the daemon's feasibility
    ! check is chosen. Linear moves follow the closest configuration along the path.
    ConfJ \On;
    ConfL \Off;
    ! Near a wrist singularity let the controller turn the torch slightly off its orientation instead of
    ! stopping (the daemon keeps the weld away from singular points; this is the margin).
    SingArea \Wrist;
    swMovesLoaded := swNMoves;
    ! IDelete first: main starts again after ExitCycle (ROS_motion.mod, same reason)
    IDelete swIntAbort;
    CONNECT swIntAbort WITH SwTrapAbort;
    IPers swAbortCount, swIntAbort;
    IDelete swIntTick;
    CONNECT swIntTick WITH SwTrapTick;
    ITimer SW_TICK_S, swIntTick;
    ! PROGRESS when the ROBOT gets there, not when the program pointer passes (it runs ahead with zones):
    ! trigger interrupts on every move (abb_motion_program_exec robot/HOME/motion_program_exec.mod uses
    ! TriggInt \Start on TriggL/TriggC/TriggJ the same way).
    IDelete swIntStarted;
    CONNECT swIntStarted WITH SwTrapStarted;
    TriggInt swTgStarted, 0 \Start, swIntStarted;
    IDelete swIntDone;
    CONNECT swIntDone WITH SwTrapDone;
    TriggInt swTgDone, 0, swIntDone;
    swLeadThroughOn := IsLeadThrough();
    ! the EGM position stream, when configured (SmartWeldEgm.mod); late-bound, so that without the EGM option
    ! (and without that module) this task still loads and serves the socket stream. TRUE without the module
    ! stops the task here with ERR_REFUNKPRC naming SwEgmStart: a configuration error, not run around.
    IF SW_EGM_STREAM THEN
      %"SwEgmStart"%;
    ENDIF
    IF NOT swArcBooked THEN
      BookErrNo ERR_SW_ARC;
      swArcBooked := TRUE;
    ENDIF
    SwWeldAlias;
  ENDPROC

  ! One connection: runs until the link fails; the handler closes the client socket and returns to main,
  ! which accepts again. An unknown error is reported, not fatal.
  PROC SwCommandSession()
    WHILE swUp DO
      ! the heartbeat first, on every turn: during a long upload a frame is always waiting, and a heartbeat
      ! only in the idle branch starved for the whole upload (issue 9)
      SwBeatIfDue;
      IF SwTryRecv() THEN
        SwDispatch;
      ELSE
        IF SwPeerSilent() SwLinkFail "daemon silent on the command channel";
        WaitTime SW_IDLE_POLL_S;
      ENDIF
    ENDWHILE
  ERROR
    IF ERRNO <> ERR_SOCK_CLOSED AND ERRNO <> ERR_SOCK_TIMEOUT AND ERRNO <> ERR_SW_LINK THEN
      TPWrite "SmartWeld motion: error " \Num:=ERRNO;
    ENDIF
    SkipWarn;
    SwLinkLost;
    RETURN;
  ENDPROC

  ! The daemon is gone: close the socket, and lead-through has no owner any more, so the arm holds.
  PROC SwLinkLost()
    SwLinkDrop;
    IF IsLeadThrough() SwSetLeadThrough FALSE;
  ENDPROC

  ! BEGIN GENERATED dispatch (rapid_gen, from protocol/behaviour.py DISPATCH): do not edit by hand
  PROC SwDispatch()
    TEST swHdr.type
    CASE SW_MSG_HEARTBEAT:
      ! a sign of life only: SwTryRecv noted the time
    CASE SW_MSG_LEADTHROUGH:
      SwCmdLeadThrough;
    CASE SW_MSG_UPLOAD_BEGIN:
      SwCmdUploadBegin;
    CASE SW_MSG_MOVE:
      SwCmdMove;
    CASE SW_MSG_UPLOAD_END:
      SwCmdUploadEnd;
    CASE SW_MSG_EXECUTE:
      SwCmdExecute;
    CASE SW_MSG_HOME:
      SwCmdHome;
    CASE SW_MSG_ABORT:
      SwCmdAbortIdle;
    CASE SW_MSG_HELLO:
      SwLinkFail "a second HELLO";
    DEFAULT:
      ! a message of the other channel (the daemon's codec never sends one)
      SwRefuse SW_ERR_BUSY;
    ENDTEST
  ENDPROC
  ! END GENERATED dispatch

  ! ------------------------------------------------------------------------------------------- lead-through
  ! THE lead-through switch: every change of lead-through goes through this routine, and only the daemon's
  ! LEADTHROUGH (or a lost link, to off) calls it: one owner. (v1 also toggled it on the ASI button here,
  ! while the daemon sent LEADTHROUGH on the same press: it could toggle twice.) Whether SetLeadThrough works
  ! on a GoFa under RobotWare 7 is not confirmed; if the cell needs another way (e.g. RWS
  ! /rw/motionsystem/mechunits/ROB_1/lead-through), only this routine changes. swLtErrno is 0 on success.
  PROC SwSetLeadThrough(bool on)
    swLtErrno := 0;
    IF on THEN
      IF NOT IsLeadThrough() SwActivateTorch;
      SetLeadThrough \On;
    ELSE
      SetLeadThrough \Off;
    ENDIF
    swLeadThroughOn := IsLeadThrough();
    IF swLeadThroughOn <> on swLtErrno := -1;
  ERROR
    swLtErrno := ERRNO;
    swLeadThroughOn := IsLeadThrough();
    SkipWarn;
    RETURN;
  ENDPROC

  ! Lead-through compensates the load of the ACTIVE tool; at program start that is tool0. A fine move to
  ! where the robot already is, with the torch, makes the torch and its load active without moving.
  PROC SwActivateTorch()
    MoveL CRobT(\Tool:=tSmartWeldTorch \WObj:=wobj0), SW_V_HOME, fine, tSmartWeldTorch \WObj:=wobj0;
  ENDPROC

  PROC SwCmdLeadThrough()
    VAR SwLeadthrough m;
    SwUnpackLeadthrough swRxPay, m;
    SwSetLeadThrough m.on = 1;
    IF swLtErrno = 0 THEN
      SwSendAck SW_ACK_OK, 0;
    ELSE
      SwSendError SW_ERR_LEADTHROUGH, swLtErrno, -1, 0, 0;
      SwSendAck SW_ACK_REFUSED, 0;
    ENDIF
  ENDPROC

  ! ------------------------------------------------------------------------------------------------ upload
  ! UPLOAD_BEGIN, MOVE x n, UPLOAD_END: only the end is answered (ACK OK with the moves stored), unless the
  ! controller refuses earlier (ACK with the refused frame's type, after an ERROR frame saying why). A bad
  ! upload is answered and the session goes on: it is the daemon's data, not the link, that is wrong.
  PROC SwCmdUploadBegin()
    VAR SwUploadBegin m;
    SwUnpackUploadBegin swRxPay, m;
    ! a new upload replaces the stored list (and discards a half-sent one)
    swNMoves := 0;
    swMovesLoaded := 0;
    swUploading := FALSE;
    IF m.n_moves > SW_MAX_MOVES THEN
      SwSendError SW_ERR_UPLOAD, 0, -1, 0, m.n_moves;
      SwSendAck SW_ACK_TOO_MANY, SW_MAX_MOVES;
      RETURN;
    ENDIF
    IF m.n_moves < 1 THEN
      SwSendError SW_ERR_UPLOAD, 0, -1, 0, 0;
      SwSendAck SW_ACK_BAD_UPLOAD, 0;
      RETURN;
    ENDIF
    swUploading := TRUE;
    swUpN := m.n_moves;
    swUpNext := 0;
    swUpSum := SW_CRC_INIT;
  ENDPROC

  PROC SwCmdMove()
    VAR SwMove m;
    VAR num i1;
    ! after a refusal the rest of that upload is ignored until the next UPLOAD_BEGIN
    IF NOT swUploading RETURN;
    SwUnpackMove swRxPay, m;
    IF m.index <> swUpNext OR m.index >= swUpN THEN
      SwUploadRefused SW_ACK_BAD_UPLOAD, SW_ERR_UPLOAD, m.index;
      RETURN;
    ENDIF
    IF NOT SwMoveValid(m) THEN
      SwUploadRefused SW_ACK_BAD_MOVE, SW_ERR_BAD_MOVE, m.index;
      RETURN;
    ENDIF
    i1 := m.index + 1;
    swCode{i1} := m.code;
    swSpeed{i1} := m.speed_mm_s;
    swZoneMm{i1} := m.zone_mm;
    ! external axes are unused (9E9); the uploaded float32 copies of 9E9 are not compared
    swTgt{i1} := [[m.t_x, m.t_y, m.t_z], [m.t_q1, m.t_q2, m.t_q3, m.t_q4],
      [m.t_cf1, m.t_cf4, m.t_cf6, m.t_cfx], [9E9, 9E9, 9E9, 9E9, 9E9, 9E9]];
    swTgt{i1}.rot := NOrient(swTgt{i1}.rot);
    swVia{i1} := swTgt{i1};
    swArc{i1} := m.arc = 1;
    swJob{i1} := m.job;
    swWire{i1} := m.wire_feed_m_min;
    swVolt{i1} := m.voltage_v;
    swWp{i1} := m.workpiece;
    IF m.code = SW_CODE_MOVEC THEN
      swVia{i1} := [[m.c_x, m.c_y, m.c_z], [m.c_q1, m.c_q2, m.c_q3, m.c_q4],
        [m.c_cf1, m.c_cf4, m.c_cf6, m.c_cfx], [9E9, 9E9, 9E9, 9E9, 9E9, 9E9]];
      swVia{i1}.rot := NOrient(swVia{i1}.rot);
    ENDIF
    ! the list CRC chains the payloads in index order (constants.upload_checksum)
    swUpSum := SwCrc(swUpSum, swRxPay, 1, SW_LEN_MOVE);
    swUpNext := swUpNext + 1;
  ENDPROC

  ! A move the controller can run: a known code, a speed in range, unit quaternions (1e-3).
  FUNC bool SwMoveValid(SwMove m)
    VAR num n;
    IF m.code <> SW_CODE_MOVEL AND m.code <> SW_CODE_MOVEC AND m.code <> SW_CODE_MOVEJ RETURN FALSE;
    IF m.speed_mm_s < SW_SPEED_MIN_MM_S OR m.speed_mm_s > SW_SPEED_MAX_MM_S RETURN FALSE;
    n := Sqrt(m.t_q1 * m.t_q1 + m.t_q2 * m.t_q2 + m.t_q3 * m.t_q3 + m.t_q4 * m.t_q4);
    IF Abs(n - 1) > 0.001 RETURN FALSE;
    IF m.code = SW_CODE_MOVEC THEN
      n := Sqrt(m.c_q1 * m.c_q1 + m.c_q2 * m.c_q2 + m.c_q3 * m.c_q3 + m.c_q4 * m.c_q4);
      IF Abs(n - 1) > 0.001 RETURN FALSE;
    ENDIF
    RETURN TRUE;
  ENDFUNC

  PROC SwUploadRefused(num status, num code, num index)
    swUploading := FALSE;
    swNMoves := 0;
    swMovesLoaded := 0;
    SwSendError code, 0, index, 0, 0;
    SwSendAck status, index;
  ENDPROC

  PROC SwCmdUploadEnd()
    VAR SwUploadEnd m;
    SwUnpackUploadEnd swRxPay, m;
    IF NOT swUploading THEN
      ! the end of an upload already refused (its ACK was sent), or an end without a beginning
      SwSendAck SW_ACK_BAD_UPLOAD, 0;
      RETURN;
    ENDIF
    swUploading := FALSE;
    IF m.n_moves <> swUpN OR swUpNext <> swUpN OR m.checksum <> swUpSum THEN
      SwSendError SW_ERR_UPLOAD, 0, -1, 0, swUpNext;
      SwSendAck SW_ACK_BAD_UPLOAD, 0;
      RETURN;
    ENDIF
    swNMoves := swUpN;
    swMovesLoaded := swNMoves;
    SwSendAck SW_ACK_OK, swNMoves;
  ENDPROC

  ! ABORT on the command channel: read only when nothing moves (during motion it comes on the stream
  ! channel), so there is nothing to stop.
  PROC SwCmdAbortIdle()
    VAR SwAbort ab;
    SwUnpackAbort swRxPay, ab;
    SwSendAck SW_ACK_OK, 0;
  ENDPROC

  ! -------------------------------------------------------------------------------------------- execution
  PROC SwCmdExecute()
    VAR SwExecute m;
    VAR num code;
    SwUnpackExecute swRxPay, m;
    code := SwRefusal(SW_MSG_EXECUTE, IsLeadThrough(), swMotorsOn, swNMoves, m.from_index);
    IF code <> 0 THEN
      SwRefuse code;
      RETURN;
    ENDIF
    swProcess := m.process;
    swPreflowS := m.preflow_ms / 1000;
    swArcTimeoutS := m.arc_timeout_ms / 1000;
    swCraterS := m.crater_fill_ms / 1000;
    swBurnbackS := m.burnback_ms / 1000;
    swPostflowS := m.postflow_ms / 1000;
    SwSendAck SW_ACK_OK, 0;
    SwRunList m.from_index;
    SwAfterMotion;
  ENDPROC

  ! The daemon's frames waited in the socket while the robot moved: that silence is not its fault.
  PROC SwAfterMotion()
    swLastRxMs := SwNowMs();
  ENDPROC

  ! Zone of an uploaded move: 0 = fine (segment ends, thesis 3.2), else ABB's zN family.
  FUNC zonedata SwZone(num mm)
    VAR zonedata z;
    IF mm <= 0 RETURN fine;
    IF mm = 1 RETURN z1;
    z := [FALSE, mm, 1.5 * mm, 1.5 * mm, 0.15 * mm, 1.5 * mm, 0.15 * mm];
    RETURN z;
  ENDFUNC

  PROC SwRunList(num from_index)
    VAR num k;
    VAR num i1;
    VAR speeddata v;
    VAR zonedata z;
    swNDone := 0;
    swMotionKind := SW_KIND_LIST;
    ! Check every target the controller's way before anything moves: CalcJointT raises ERR_ROBLIMIT or
    ! ERR_OUTSIDE_REACH, which the handler reports with the move index, so a bad list never starts.
    k := from_index;
    WHILE k < swNMoves DO
      i1 := k + 1;
      swCurMove := k;
      swJt := CalcJointT(swTgt{i1}, tSmartWeldTorch \WObj:=wobj0);
      IF swCode{i1} = SW_CODE_MOVEC swJt := CalcJointT(swVia{i1}, tSmartWeldTorch \WObj:=wobj0);
      k := k + 1;
    ENDWHILE
    swStartIdx := from_index;
    swDoneIdx := from_index;
    swExecuting := TRUE;
    k := from_index;
    WHILE k < swNMoves DO
      i1 := k + 1;
      swCurMove := k;
      ! the uploaded speed is the TCP speed; orientation and external-axis speeds as ABB's v100 family
      v := [swSpeed{i1}, SW_V_ORI_DEG_S, 5000, 1000];
      z := SwZone(swZoneMm{i1});
      ! the weld process: the arc starts and ends at rest, on the start point of the first arc move of a
      ! run and on the end point of its last (SwArcStart, SwArcEnd); a dry run leaves every output alone
      IF swProcess = SW_PROC_ARC THEN
        IF swArc{i1} AND NOT swArcLit THEN
          WaitRob \InPos;
          SwArcStart k;
        ELSEIF NOT swArc{i1} AND swArcLit THEN
          WaitRob \InPos;
          SwArcEnd k - 1;
        ENDIF
      ENDIF
      TEST swCode{i1}
      CASE SW_CODE_MOVEL:
        TriggL swTgt{i1}, v, swTgStarted \T2:=swTgDone, z, tSmartWeldTorch \WObj:=wobj0;
      CASE SW_CODE_MOVEC:
        TriggC swVia{i1}, swTgt{i1}, v, swTgStarted \T2:=swTgDone, z, tSmartWeldTorch \WObj:=wobj0;
      DEFAULT:
        TriggJ swTgt{i1}, v, swTgStarted \T2:=swTgDone, z, tSmartWeldTorch \WObj:=wobj0;
      ENDTEST
      k := k + 1;
    ENDWHILE
    WaitRob \InPos;
    IF swArcLit SwArcEnd swNMoves - 1;
    ! the last move's DONE TRAP runs as the robot arrives; wait for it so PROGRESS comes before EXEC_DONE
    WaitUntil swDoneIdx >= swNMoves \MaxTime:=1;
    swExecuting := FALSE;
    swMotionKind := 0;
    swCurMove := -1;
    SwSendExecDone SW_EXEC_OK;
  ERROR
    IF ERRNO = ERR_WAIT_MAXTIME THEN
      SkipWarn;
      TRYNEXT;
    ENDIF
    swExecuting := FALSE;
    swMotionKind := 0;
    SwWeldOff;
    IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT OR ERRNO = ERR_SW_LINK RAISE;
    IF ERRNO = ERR_SW_ARC THEN
      ! SwArcStart has reported it (ARC NO_IGNITION, ERROR ARC_IGNITION): the list ends here
      swCurMove := -1;
      SwSendExecDone SW_EXEC_ERROR;
      SkipWarn;
      RETURN;
    ENDIF
    SwReportMotionError ERRNO, swCurMove;
    SwSendExecDone SW_EXEC_ERROR;
    swCurMove := -1;
    SkipWarn;
    RETURN;
  ENDPROC

  ! ------------------------------------------------------------------------------------------------ homing
  PROC SwCmdHome()
    VAR SwHome m;
    VAR num code;
    SwUnpackHome swRxPay, m;
    code := SwRefusal(SW_MSG_HOME, IsLeadThrough(), swMotorsOn, swNMoves, 0);
    IF code <> 0 THEN
      SwRefuse code;
      RETURN;
    ENDIF
    SwSendAck SW_ACK_OK, 0;
    SwGoHome m.j6_sign;
    SwAfterMotion;
  ENDPROC

  ! Home with J6 at -180 (j6_sign < 0: clockwise demonstrations) or +180 deg (thesis 3.1).
  PROC SwGoHome(num j6_sign)
    VAR jointtarget jt;
    jt := SW_HOME;
    jt.robax.rax_6 := 180;
    IF j6_sign < 0 jt.robax.rax_6 := -180;
    swMotionKind := SW_KIND_HOME;
    swCurMove := -1;
    swExecuting := TRUE;
    MoveAbsJ jt \NoEOffs, SW_V_HOME, fine, tSmartWeldTorch;
    swExecuting := FALSE;
    swMotionKind := 0;
    SwSendHomeDone SW_EXEC_OK;
  ERROR
    swExecuting := FALSE;
    swMotionKind := 0;
    IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT OR ERRNO = ERR_SW_LINK RAISE;
    SwReportMotionError ERRNO, -1;
    SwSendHomeDone SW_EXEC_ERROR;
    SkipWarn;
    RETURN;
  ENDPROC

  PROC SwSendHomeDone(num status)
    VAR SwHomeDone d;
    VAR jointtarget jt;
    jt := CJointT();
    d.status := status;
    d.j6_deg := jt.robax.rax_6;
    SwPackHomeDone swTx, swTxSeq, d;
    SwSend;
  ENDPROC

  ! ---------------------------------------------------------------------------------------- leaving a move
  ! Stop the robot on its path, forget the path, and leave the move: ExitCycle restarts main with the data
  ! kept, and SwAfterExit reports what happened. Returning from the TRAP instead would resume the interrupted
  ! move instruction (with zones the program pointer is already on the next move). Source: ROS-Industrial
  ! abb_driver rapid/ROS_motion.mod, abort_trajectory and clear_path.
  PROC SwExit(num reason)
    IF NOT (IsStopMoveAct(\FromMoveTask) OR IsStopMoveAct(\FromNonMoveTask)) StopMove;
    ClearPath;
    StartMove;
    swExitPending := TRUE;
    swExitReason := reason;
    ExitCycle;
  ENDPROC

  ! main after an ExitCycle from SwExit: EXEC_DONE(ABORTED) or HOME_DONE(ABORTED) to the daemon that asked
  ! for the abort, or, if the daemon's link is what was lost, close the socket and accept again.
  PROC SwAfterExit()
    VAR num kind;
    kind := swMotionKind;
    swExitPending := FALSE;
    swExecuting := FALSE;
    swMotionKind := 0;
    swCurMove := -1;
    ! whatever left the move, the weld stops with it
    SwWeldOff;
    IF swExitReason = SW_ABORT_LINK_LOST OR NOT swUp THEN
      SwLinkLost;
      RETURN;
    ENDIF
    IF swExitReason = SW_EXIT_ARC_LOST THEN
      ! SwTrapArcLost has reported where (ARC ARC_LOST, ERROR ARC_LOST)
      SwSendExecDone SW_EXEC_ERROR;
      SwAfterMotion;
      RETURN;
    ENDIF
    IF kind = SW_KIND_HOME THEN
      SwSendHomeDone SW_EXEC_ABORTED;
    ELSE
      SwSendExecDone SW_EXEC_ABORTED;
    ENDIF
    SwAfterMotion;
  ERROR
    SkipWarn;
    SwLinkLost;
    RETURN;
  ENDPROC

  ! ---------------------------------------------------------------------------------------- the weld process
  ! What export-rapid's ArcStart / ArcEnd / ArcLost do (docs/welding.md), driven by the uploaded arc flags
  ! and EXECUTE's schedule; the sim does the same (smartweldd/sim/arc.py, docs/protocol.md rows A1-A5).

  ! Map the weld signal names onto this task's signals. One missing: no arc can be struck, and a list with
  ! process ARC stops at its first weld with NO_IGNITION (a dry run still runs).
  PROC SwWeldAlias()
    swHaveWeld := FALSE;
    AliasIO SW_SIG_WELD_TORCH, swDoTorch;
    AliasIO SW_SIG_WELD_GAS, swDoGas;
    AliasIO SW_SIG_WELD_JOB, swGoJob;
    AliasIO SW_SIG_WIRE_FEED, swAoWire;
    AliasIO SW_SIG_WELD_VOLTAGE, swAoVolt;
    AliasIO SW_SIG_ARC_OK, swDiArcOk;
    swHaveWeld := TRUE;
  ERROR
    TPWrite "SmartWeld: a weld signal is missing, no arc can be struck";
    SkipWarn;
    RETURN;
  ENDPROC

  ! At rest on the start point of move k: weld data, gas, pre-flow, trigger, then the arc-established input
  ! within the timeout. No arc: trigger and gas off, ARC NO_IGNITION + ERROR ARC_IGNITION, and ERR_SW_ARC
  ! ends the list (SwRunList's handler sends EXEC_DONE ERROR).
  PROC SwArcStart(num k)
    VAR num i1;
    i1 := k + 1;
    swMoveStart := SwTcpNow();
    IF NOT swHaveWeld THEN
      SwArcFault swTx, SW_ARC_NO_IGNITION, SW_ERR_ARC_IGNITION, k, 0;
      RAISE ERR_SW_ARC;
    ENDIF
    IF swJob{i1} >= 0 THEN
      SetGO swGoJob, swJob{i1};
    ELSE
      SetAO swAoWire, swWire{i1};
      SetAO swAoVolt, swVolt{i1};
    ENDIF
    SetDO swDoGas, 1;
    SwSendArc swTx, SW_ARC_GAS_ON, k, 0;
    WaitTime swPreflowS;
    SetDO swDoTorch, 1;
    WaitDI swDiArcOk, 1 \MaxTime:=swArcTimeoutS \TimeFlag:=swArcLate;
    IF swArcLate THEN
      SetDO swDoTorch, 0;
      SetDO swDoGas, 0;
      SwArcFault swTx, SW_ARC_NO_IGNITION, SW_ERR_ARC_IGNITION, k, 0;
      RAISE ERR_SW_ARC;
    ENDIF
    swArcLit := TRUE;
    SwSendArc swTx, SW_ARC_ARC_ON, k, 0;
    IDelete swIntArcLost;
    CONNECT swIntArcLost WITH SwTrapArcLost;
    ISignalDI swDiArcOk, 0, swIntArcLost;
  ENDPROC

  ! At rest on the end point of move k, the last of the weld: crater fill with the arc on, trigger off,
  ! burnback, post-flow, gas off. The interrupt goes first: the arc going out now is not a fault.
  PROC SwArcEnd(num k)
    IDelete swIntArcLost;
    WaitTime swCraterS;
    SetDO swDoTorch, 0;
    swArcLit := FALSE;
    SwSendArc swTx, SW_ARC_ARC_OFF, k, SwAlong();
    WaitTime swBurnbackS;
    WaitTime swPostflowS;
    SetDO swDoGas, 0;
    SwSendArc swTx, SW_ARC_GAS_OFF, k, SwAlong();
  ENDPROC

  ! Trigger and gas off, no interrupt: after any stop (abort, lost link, a motion error, an arc fault).
  PROC SwWeldOff()
    IDelete swIntArcLost;
    swArcLit := FALSE;
    IF NOT swHaveWeld RETURN;
    SetDO swDoTorch, 0;
    SetDO swDoGas, 0;
  ENDPROC

  ! The TCP position now, with the torch (CRobT).
  FUNC pos SwTcpNow()
    VAR robtarget r;
    r := CRobT(\Tool:=tSmartWeldTorch \WObj:=wobj0);
    RETURN r.trans;
  ENDFUNC

  ! The straight distance from the running move's start point to the TCP now (mm).
  FUNC num SwAlong()
    RETURN Distance(SwTcpNow(), swMoveStart);
  ENDFUNC

  ! ARC(event, move k, its workpiece, mm along it, the TCP position, the wire clock), built in raw.
  PROC SwSendArc(VAR rawbytes raw, num event, num k, num along)
    VAR SwArc a;
    VAR pos p;
    VAR num i1;
    i1 := k + 1;
    p := SwTcpNow();
    a.event := event;
    a.move_index := k;
    a.workpiece := swWp{i1};
    a.along_mm := along;
    a.x := p.x;
    a.y := p.y;
    a.z := p.z;
    a.t_ms := SwWireMs();
    SwPackArc raw, swTxSeq, a;
    SwSendFrom raw;
  ENDPROC

  ! An arc fault: ARC(event) with where, then ERROR(code, move k, value = mm along), and the event log.
  PROC SwArcFault(VAR rawbytes raw, num event, num code, num k, num along)
    VAR SwError e;
    SwSendArc raw, event, k, along;
    e.code := code;
    e.rapid_errno := 0;
    e.move_index := k;
    e.joint := 0;
    e.value := along;
    SwPackError raw, swTxSeq, e;
    SwSendFrom raw;
    ErrWrite "SmartWeld: arc fault", "no arc or arc lost at move " + NumToStr(k, 0) + ", "
      + NumToStr(along, 1) + " mm along it";
  ENDPROC

  ! The arc-established input dropped while the torch moved with the arc on: stop on the path, trigger and
  ! gas off, report where (the move the robot is on and how far along it), and leave the move.
  TRAP SwTrapArcLost
    IF NOT swArcLit OR swMotionKind <> SW_KIND_LIST RETURN;
    StopMove;
    SetDO swDoTorch, 0;
    SetDO swDoGas, 0;
    swArcLit := FALSE;
    SwArcLostReport;
    SwExit SW_EXIT_ARC_LOST;
  ENDTRAP

  ! The report of SwTrapArcLost, in the TRAP's own buffer; a socket that fails here is a lost link.
  PROC SwArcLostReport()
    SwArcFault swTxTrap, SW_ARC_ARC_LOST, SW_ERR_ARC_LOST, swStartIdx - 1, SwAlong();
  ERROR
    SkipWarn;
    SwExit SW_ABORT_LINK_LOST;
  ENDPROC

  ! ------------------------------------------------------------------------------------------------ helpers
  ! A RAPID error during motion as an ERROR frame: the protocol code and the move (behaviour.motion_error).
  ! RAPID cannot tell which joint; only an unknown error carries its ERRNO.
  PROC SwReportMotionError(num err, num move_index)
    TPWrite "SmartWeld: motion error at move " \Num:=move_index;
    TEST err
    CASE ERR_ROBLIMIT:
      SwSendError SW_ERR_JOINT_LIMIT, 0, move_index, 0, 0;
    CASE ERR_OUTSIDE_REACH:
      SwSendError SW_ERR_OUT_OF_REACH, 0, move_index, 0, 0;
    DEFAULT:
      SwSendError SW_ERR_INTERNAL, err, move_index, 0, 0;
    ENDTEST
  ENDPROC

  PROC SwSendExecDone(num status)
    VAR SwExecDone d;
    d.status := status;
    d.n_done := swNDone;
    SwPackExecDone swTx, swTxSeq, d;
    SwSend;
  ENDPROC

  ! PROGRESS from a trigger TRAP, in its own buffer; a socket that fails here is a lost link: stop.
  PROC SwTrapProgress(num k, num phase)
    VAR SwProgress p;
    p.move_index := k;
    p.phase := phase;
    p.t_ms := SwWireMs();
    SwPackProgress swTxTrap, swTxSeq, p;
    SwSendFrom swTxTrap;
  ERROR
    SkipWarn;
    SwExit SW_ABORT_LINK_LOST;
  ENDPROC

  ! The robot starts move swStartIdx (TriggInt \Start on its Trigg instruction).
  TRAP SwTrapStarted
    swMoveStart := SwTcpNow();
    SwTrapProgress swStartIdx, SW_PHASE_STARTED;
    swStartIdx := swStartIdx + 1;
  ENDTRAP

  ! The robot reaches the end of move swDoneIdx (TriggInt at distance 0 from its end point; with a zone,
  ! the middle of the corner path).
  TRAP SwTrapDone
    swNDone := swNDone + 1;
    SwTrapProgress swDoneIdx, SW_PHASE_DONE;
    swDoneIdx := swDoneIdx + 1;
  ENDTRAP

  ! ABORT from the daemon, or the daemon's link lost, passed on by the background task (swAbortCount
  ! changed, swAbortReason says which). Only motion is stopped: idle, there is nothing to do.
  TRAP SwTrapAbort
    IF swMotionKind = 0 RETURN;
    SwExit swAbortReason;
  ENDTRAP

  ! Every SW_TICK_S, also during motion: tell the background task this program runs (a stopped task runs
  ! no TRAPs, so the tick stops with it), and whether the robot is in lead-through.
  TRAP SwTrapTick
    swMotionTick := (swMotionTick + 1) MOD 65536;
    swLeadThroughOn := IsLeadThrough();
  ENDTRAP
ENDMODULE
