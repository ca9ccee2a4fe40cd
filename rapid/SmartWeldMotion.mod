MODULE SmartWeldMotion
  ! The motion task (T_ROB1): serves the COMMAND channel (docs/protocol.md). It switches lead-through,
  ! stores an uploaded move list (up to SW_MAX_MOVES moves: code, speed, zone, target, circle point), runs
  ! it with MoveL / MoveC / MoveJ and the torch tool, reporting PROGRESS per move and EXEC_DONE at the end,
  ! and homes with J6 at -180 or +180 deg (thesis 3.1).
  !
  ! While the robot moves this task is inside a move instruction and cannot read its socket, so ABORT comes
  ! through the background task: it increments the PERS swAbortCount, and the IPers interrupt below stops the
  ! robot on its path, clears the path and lets the list loop end with EXEC_DONE(ABORTED).
  !
  ! Motion errors (a joint out of range, a target out of reach) are caught by the ERROR handlers and
  ! REPORTED (ERROR frame with the RAPID error number and the move index, then EXEC_DONE(ERROR) or
  ! HOME_DONE(ERROR)); the program keeps serving. Socket errors close the client socket and accept again.

  ! -- the move list (RAPID arrays are 1-based: move index k is element k + 1)
  VAR robtarget swTgt{SW_MAX_MOVES};
  VAR robtarget swVia{SW_MAX_MOVES};
  VAR num swCode{SW_MAX_MOVES};
  VAR num swSpeed{SW_MAX_MOVES};
  VAR num swZoneMm{SW_MAX_MOVES};
  VAR num swNMoves := 0;
  ! -- the upload in progress
  VAR bool swUploading := FALSE;
  VAR num swUpN := 0;
  VAR num swUpNext := 0;
  VAR num swUpSum := 0;
  ! -- execution
  VAR bool swAborted := FALSE;
  VAR num swCurMove := -1;
  VAR num swNDone := 0;
  VAR jointtarget swJt;
  VAR intnum swIntAbort;
  VAR intnum swIntTick;
  VAR num swUpSeen := 0;
  VAR num swLtErrno := 0;

  PROC main()
    SwMotionInit;
    WHILE TRUE DO
      SwLinkAccept SW_CMD_PORT, SW_CHAN_COMMAND, SW_MAX_MOVES;
      IF swUp THEN
        SwCommandSession;
      ELSE
        SwLocalDuties;
      ENDIF
    ENDWHILE
  ENDPROC

  PROC SwMotionInit()
    SwLinkInit;
    ! MoveJ honours each target's confdata: that is how the J6 branch planned by the daemon's feasibility
    ! check is chosen. Linear moves follow the closest configuration along the path.
    ConfJ \On;
    ConfL \Off;
    swExecuting := FALSE;
    swNMoves := 0;
    swMovesLoaded := 0;
    IDelete swIntAbort;
    CONNECT swIntAbort WITH SwTrapAbort;
    IPers swAbortCount, swIntAbort;
    IDelete swIntTick;
    CONNECT swIntTick WITH SwTrapTick;
    ITimer 0.5, swIntTick;
    swUpSeen := swUpPressCount;
    swLeadThroughOn := IsLeadThrough();
  ENDPROC

  ! One connection: runs until the link fails; the handler closes the client socket (SwLinkAccept reopens
  ! the sockets) and returns to main, which accepts again. An unknown error is reported, not fatal.
  PROC SwCommandSession()
    WHILE swUp DO
      IF SwTryRecv() THEN
        SwDispatch;
      ELSE
        SwLocalDuties;
        SwBeatIfDue;
        IF SwPeerSilent() SwLinkFail "daemon silent on the command channel";
        WaitTime SW_IDLE_POLL_S;
      ENDIF
    ENDWHILE
  ERROR
    IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT OR ERRNO = ERR_SW_LINK THEN
      SkipWarn;
      SwLinkDrop;
      RETURN;
    ENDIF
    TPWrite "SmartWeld motion: error " \Num:=ERRNO;
    SkipWarn;
    SwLinkDrop;
    RETURN;
  ENDPROC

  PROC SwDispatch()
    VAR SwAbort ab;
    TEST swHdr.type
    CASE SW_MSG_HEARTBEAT:
      ! liveness only: SwTryRecv noted the time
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
      ! Read here only when nothing moves (during motion this task is inside MoveL): nothing to stop.
      SwUnpackAbort swRxPay, ab;
      swAbortReason := ab.reason;
      SwSendAck SW_ACK_OK, 0;
    CASE SW_MSG_HELLO:
      SwLinkFail "a second HELLO";
    DEFAULT:
      ! a stream-channel message on the command channel
      SwSendError SW_ERR_INTERNAL, 0, -1, 0, 0;
      SwSendAck SW_ACK_REFUSED, 0;
    ENDTEST
  ENDPROC

  ! ------------------------------------------------------------------------------------------- lead-through
  ! THE lead-through switch: every change of lead-through goes through this routine. Whether SetLeadThrough
  ! works on a GoFa under RobotWare 7 is not confirmed; if the cell needs another way (e.g. RWS
  ! /rw/motionsystem/mechunits/ROB_1/lead-through), only this routine changes. swLtErrno is 0 on success.
  PROC SwSetLeadThrough(bool on)
    swLtErrno := 0;
    IF on THEN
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

  ! The ASI up button toggles lead-through here (thesis 3.1, SW_LOCAL_LEADTHROUGH), with or without the
  ! daemon. Runs only while idle; presses during motion were dropped by SwForgetPresses.
  PROC SwLocalDuties()
    IF swUpPressCount <> swUpSeen THEN
      swUpSeen := swUpPressCount;
      IF SW_LOCAL_LEADTHROUGH SwSetLeadThrough NOT IsLeadThrough();
    ENDIF
  ENDPROC

  ! An up press while the robot moved must not make the arm compliant once it stops.
  PROC SwForgetPresses()
    swUpSeen := swUpPressCount;
  ENDPROC

  ! ------------------------------------------------------------------------------------------------ upload
  ! UPLOAD_BEGIN, MOVE x n, UPLOAD_END: only the end is answered (ACK OK with the moves stored), unless the
  ! controller refuses earlier (ACK with the refused frame's type, after an ERROR frame saying why).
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

  ! -------------------------------------------------------------------------------------------- execution
  ! Motion needs lead-through off and the motors on; otherwise ERROR + ACK REFUSED and FALSE.
  FUNC bool SwMotionAllowed()
    IF IsLeadThrough() THEN
      SwSendError SW_ERR_BUSY, 0, -1, 0, 0;
      SwSendAck SW_ACK_REFUSED, 0;
      RETURN FALSE;
    ENDIF
    IF NOT swMotorsOn THEN
      SwSendError SW_ERR_MOTORS_OFF, 0, -1, 0, 0;
      SwSendAck SW_ACK_REFUSED, 0;
      RETURN FALSE;
    ENDIF
    RETURN TRUE;
  ENDFUNC

  PROC SwCmdExecute()
    VAR SwExecute m;
    SwUnpackExecute swRxPay, m;
    IF swNMoves = 0 OR m.from_index >= swNMoves THEN
      SwSendError SW_ERR_NO_PROGRAM, 0, -1, 0, swNMoves;
      SwSendAck SW_ACK_REFUSED, 0;
      RETURN;
    ENDIF
    IF NOT SwMotionAllowed() RETURN;
    SwSendAck SW_ACK_OK, 0;
    SwRunList m.from_index;
    SwForgetPresses;
    ! the daemon's frames waited in the socket while the robot moved: silence is not its fault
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
    swAborted := FALSE;
    swNDone := 0;
    swExecuting := TRUE;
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
    k := from_index;
    WHILE k < swNMoves AND NOT swAborted DO
      i1 := k + 1;
      swCurMove := k;
      SwSendProgress k, SW_PHASE_STARTED;
      ! the uploaded speed is the TCP speed; orientation and external-axis speeds as ABB's v100 family
      v := [swSpeed{i1}, SW_V_ORI_DEG_S, 5000, 1000];
      z := SwZone(swZoneMm{i1});
      TEST swCode{i1}
      CASE SW_CODE_MOVEL:
        MoveL swTgt{i1}, v, z, tSmartWeldTorch \WObj:=wobj0;
      CASE SW_CODE_MOVEC:
        MoveC swVia{i1}, swTgt{i1}, v, z, tSmartWeldTorch \WObj:=wobj0;
      DEFAULT:
        MoveJ swTgt{i1}, v, z, tSmartWeldTorch \WObj:=wobj0;
      ENDTEST
      IF NOT swAborted THEN
        SwSendProgress k, SW_PHASE_DONE;
        swNDone := swNDone + 1;
      ENDIF
      SwBeatIfDue;
      k := k + 1;
    ENDWHILE
    WaitRob \InPos;
    swExecuting := FALSE;
    swCurMove := -1;
    IF swAborted THEN
      SwSendExecDone SW_EXEC_ABORTED;
    ELSE
      SwSendExecDone SW_EXEC_OK;
    ENDIF
  ERROR
    SwHaltMotion;
    swExecuting := FALSE;
    IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT OR ERRNO = ERR_SW_LINK THEN
      ! the daemon is gone in the middle of the list: the robot stays where it stopped, unsupervised
      ! welding is worse than an unfinished seam
      RAISE;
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
    SwUnpackHome swRxPay, m;
    IF NOT SwMotionAllowed() RETURN;
    SwSendAck SW_ACK_OK, 0;
    SwGoHome m.j6_sign;
    SwForgetPresses;
    swLastRxMs := SwNowMs();
  ENDPROC

  ! Home with J6 at -180 (j6_sign < 0: clockwise demonstrations) or +180 deg (thesis 3.1).
  PROC SwGoHome(num j6_sign)
    VAR jointtarget jt;
    VAR SwHomeDone d;
    jt := SW_HOME;
    jt.robax.rax_6 := 180;
    IF j6_sign < 0 jt.robax.rax_6 := -180;
    swAborted := FALSE;
    swExecuting := TRUE;
    swCurMove := -1;
    MoveAbsJ jt \NoEOffs, SW_V_HOME, fine, tSmartWeldTorch;
    swExecuting := FALSE;
    d.status := SW_EXEC_OK;
    IF swAborted d.status := SW_EXEC_ABORTED;
    jt := CJointT();
    d.j6_deg := jt.robax.rax_6;
    SwPackHomeDone swTx, swTxSeq, d;
    SwSend;
  ERROR
    SwHaltMotion;
    swExecuting := FALSE;
    IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT OR ERRNO = ERR_SW_LINK RAISE;
    SwReportMotionError ERRNO, -1;
    jt := CJointT();
    d.status := SW_EXEC_ERROR;
    d.j6_deg := jt.robax.rax_6;
    SwPackHomeDone swTx, swTxSeq, d;
    SwSend;
    SkipWarn;
    RETURN;
  ENDPROC

  ! ------------------------------------------------------------------------------------------------ helpers
  ! Stop on the path, forget what is planned, and be ready to move again.
  PROC SwHaltMotion()
    StopMove;
    ClearPath;
    StartMove;
  ENDPROC

  ! A RAPID error during motion as an ERROR frame: the protocol code, the RAPID error number, the move.
  PROC SwReportMotionError(num err, num move_index)
    VAR num code;
    TEST err
    CASE ERR_ROBLIMIT:
      code := SW_ERR_JOINT_LIMIT;
    CASE ERR_OUTSIDE_REACH:
      code := SW_ERR_OUT_OF_REACH;
    DEFAULT:
      code := SW_ERR_INTERNAL;
    ENDTEST
    TPWrite "SmartWeld: motion error at move " \Num:=move_index;
    SwSendError code, err, move_index, 0, 0;
  ENDPROC

  PROC SwSendProgress(num k, num phase)
    VAR SwProgress p;
    p.move_index := k;
    p.phase := phase;
    p.t_ms := SwWireMs();
    SwPackProgress swTx, swTxSeq, p;
    SwSend;
  ENDPROC

  PROC SwSendExecDone(num status)
    VAR SwExecDone d;
    d.status := status;
    d.n_done := swNDone;
    SwPackExecDone swTx, swTxSeq, d;
    SwSend;
  ENDPROC

  ! ABORT from the daemon, passed on by the background task (swAbortCount changed). Stop on the path and
  ! drop the rest of it; the list loop sees swAborted and ends with EXEC_DONE(ABORTED).
  TRAP SwTrapAbort
    swAborted := TRUE;
    IF swExecuting THEN
      StopMove;
      ClearPath;
      StartMove;
    ENDIF
  ENDTRAP

  ! Twice a second, also during motion: tell the background task this program runs, and whether the
  ! robot is in lead-through (it may also be switched on the FlexPendant).
  TRAP SwTrapTick
    swMotionTick := (swMotionTick + 1) MOD 65536;
    swLeadThroughOn := IsLeadThrough();
  ENDTRAP
ENDMODULE
