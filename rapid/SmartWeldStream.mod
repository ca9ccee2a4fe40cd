MODULE SmartWeldStream
  ! The background task (semistatic, no robot): serves the STREAM channel. Every cycle it reads the
  ! daemon's frames (STREAM on/off, LIGHT, ABORT, HEARTBEAT), watches the ASI buttons, and when the stream
  ! is on sends one JOINTS sample: CJointT and CRobT of the motion task's robot with the controller's
  ! millisecond clock. It also sends the controller STATE on change and every second.
  !
  ! ABORT must work while the motion task is inside MoveL and cannot read its own socket, so it arrives here
  ! and is passed on through the PERS swAbortCount, on which the motion task has an IPers interrupt.
  !
  ! It also SUPERVISES the motion: when the daemon's link is lost (no whole frame for timeout_ms, the socket
  ! closed, a bad frame) while a list or homing runs, it passes an abort with reason LINK_LOST to the motion
  ! task, which stops the robot within the same timeout (SmartWeldMotion.mod, SwTrapAbort). A pulled cable
  ! sends no RST: only this silence shows it.
  !
  ! The cycle is scheduled against ClkRead deadlines (not a fixed WaitTime), so the work of a cycle does not
  ! add to its period: 10 ms = 100 Hz by default. Each sample carries a counter and the controller time, so
  ! the daemon sees a late or lost sample instead of guessing. This task's clock is the wire clock.

  VAR bool swStreamOn := FALSE;
  VAR num swPeriodS := 0.01;
  VAR dnum swSample := 0;
  VAR clock swLoopClk;
  VAR num swNextS := 0;
  ! signals (AliasIO from the names in SmartWeldConfig.sys)
  VAR signaldi swDiUp;
  VAR signaldi swDiDown;
  VAR signaldo swDoMotors;
  VAR signalgo swGoRed;
  VAR signalgo swGoGreen;
  VAR signalgo swGoBlue;
  VAR signalgo swGoPeriod;
  VAR bool swHaveUp := FALSE;
  VAR bool swHaveDown := FALSE;
  VAR bool swHaveMotors := FALSE;
  VAR bool swHaveLight := FALSE;
  VAR bool swHavePeriod := FALSE;
  VAR num swAliasStep := 0;
  ! buttons, index 1 = up, 2 = down: raw level, debounced level, since when the raw level holds
  VAR num swBtnRaw{2};
  VAR num swBtnStable{2};
  VAR dnum swBtnSince{2};
  VAR num swEdgeNo := 0;
  ! state reporting
  VAR SwState swPrev;
  VAR dnum swLastStateMs := 0;
  VAR num swSeenTick := -1;
  VAR num swCycle := 0;
  VAR dnum swSeenTickMs := 0;

  PROC main()
    ! this task's clock is the wire clock of both channels (SmartWeldLink.sys, swWireNowMs)
    swClockOwner := TRUE;
    SwLinkInit;
    SwAliasSignals;
    SwButtonsReset;
    ! no daemon yet: the ring says so
    SwSetLight SW_COLOUR_RED, 1;
    WHILE TRUE DO
      SwLinkAccept SW_STREAM_PORT, SW_CHAN_STREAM, 0;
      IF swUp THEN
        SwStreamSession;
      ELSE
        ! no daemon: keep the debounced levels current, so a button held while it connects is no edge
        SwButtonsPoll;
        IF swHaveMotors swMotorsOn := DOutput(swDoMotors) = 1;
        swWireNowMs := SwNowMs();
      ENDIF
    ENDWHILE
  ENDPROC

  ! One connection: runs until the link fails; the handler stops any motion, closes the client socket
  ! (sockets are reopened by SwLinkAccept) and returns to main, which accepts again.
  PROC SwStreamSession()
    swStreamOn := FALSE;
    swSample := 0;
    swLastStateMs := 0;
    ClkReset swLoopClk;
    ClkStart swLoopClk;
    swNextS := 0;
    WHILE swUp DO
      SwStreamCycle;
    ENDWHILE
  ERROR
    IF ERRNO <> ERR_SOCK_CLOSED AND ERRNO <> ERR_SOCK_TIMEOUT AND ERRNO <> ERR_SW_LINK THEN
      ! an unexpected error must not stop the stream task for good: report it, drop the link, serve again
      TPWrite "SmartWeld stream: error " \Num:=ERRNO;
    ENDIF
    SkipWarn;
    SwLinkDrop;
    swStreamOn := FALSE;
    SwLinkLostInMotion;
    SwSetLight SW_COLOUR_RED, 1;
    RETURN;
  ENDPROC

  ! The daemon's link is gone: nobody supervises the robot any more, so a running list or homing stops
  ! (the motion task's IPers TRAP on swAbortCount, reason LINK_LOST).
  PROC SwLinkLostInMotion()
    IF swExecuting THEN
      swAbortReason := SW_ABORT_LINK_LOST;
      swAbortCount := swAbortCount + 1;
    ENDIF
  ENDPROC

  PROC SwStreamCycle()
    VAR num tnow;
    VAR num n := 0;
    VAR bool more := TRUE;
    ! at most 8 frames per cycle, so a flood cannot starve the samples
    WHILE more DO
      more := FALSE;
      IF n < 8 THEN
        IF SwTryRecv() THEN
          SwStreamDispatch;
          n := n + 1;
          more := TRUE;
        ENDIF
      ENDIF
    ENDWHILE
    SwButtonsPoll;
    IF swStreamOn SwSendSample;
    ! the state changes slowly: look at it every 5th cycle (20 ms at 250 Hz) to keep the cycle short
    swCycle := (swCycle + 1) MOD 5;
    IF swCycle = 0 SwStateIfDue;
    SwBeatIfDue;
    IF SwPeerSilent() SwLinkFail "daemon silent on the stream channel";
    swNextS := swNextS + swPeriodS;
    tnow := ClkRead(swLoopClk \HighRes);
    IF swNextS > tnow THEN
      WaitTime swNextS - tnow;
    ELSEIF tnow - swNextS > SW_STREAM_RESYNC_S THEN
      swNextS := tnow;
    ENDIF
    ! keep the float32 schedule clock small (see SwNowMs)
    IF tnow > 600 THEN
      ClkReset swLoopClk;
      ClkStart swLoopClk;
      swNextS := swNextS - tnow;
    ENDIF
  ENDPROC

  ! BEGIN GENERATED dispatch (rapid_gen, from protocol/behaviour.py DISPATCH): do not edit by hand
  PROC SwStreamDispatch()
    TEST swHdr.type
    CASE SW_MSG_HEARTBEAT:
      ! a sign of life only: SwTryRecv noted the time
    CASE SW_MSG_STREAM:
      SwStmStream;
    CASE SW_MSG_LIGHT:
      SwStmLight;
    CASE SW_MSG_ABORT:
      SwStmAbort;
    CASE SW_MSG_HELLO:
      SwLinkFail "a second HELLO";
    DEFAULT:
      ! a message of the other channel (the daemon's codec never sends one)
      SwRefuse SW_ERR_BUSY;
    ENDTEST
  ENDPROC
  ! END GENERATED dispatch

  PROC SwStmStream()
    VAR SwStream sc;
    VAR num period;
    SwUnpackStream swRxPay, sc;
    IF sc.on = 1 THEN
      period := sc.period_ms;
      IF period < SW_STREAM_PERIOD_MIN_MS period := SW_STREAM_PERIOD_MIN_MS;
      IF period > SW_STREAM_PERIOD_MAX_MS period := SW_STREAM_PERIOD_MAX_MS;
      ! the sample counter starts at 0 with every STREAM on (a gap in it = a lost sample)
      swSample := 0;
      swPeriodS := period / 1000;
      swStreamOn := TRUE;
    ELSE
      swStreamOn := FALSE;
    ENDIF
    SwSendAck SW_ACK_OK, 0;
  ENDPROC

  PROC SwStmLight()
    VAR SwLight lt;
    SwUnpackLight swRxPay, lt;
    SwSetLight lt.colour, lt.blink;
    SwSendAck SW_ACK_OK, 0;
  ENDPROC

  PROC SwStmAbort()
    VAR SwAbort ab;
    SwUnpackAbort swRxPay, ab;
    swAbortReason := ab.reason;
    ! the motion task's IPers interrupt fires on this change (SmartWeldMotion.mod, SwTrapAbort)
    swAbortCount := swAbortCount + 1;
    SwSendAck SW_ACK_OK, 0;
  ENDPROC

  PROC SwSendSample()
    VAR SwJoints s;
    VAR jointtarget jt;
    VAR robtarget p;
    s.t_ms := SwWireMs();
    jt := CJointT(\TaskRef:=T_ROB1Id);
    s.sample := swSample;
    s.flags := 0;
    s.j1 := jt.robax.rax_1;
    s.j2 := jt.robax.rax_2;
    s.j3 := jt.robax.rax_3;
    s.j4 := jt.robax.rax_4;
    s.j5 := jt.robax.rax_5;
    s.j6 := jt.robax.rax_6;
    s.x := 0;
    s.y := 0;
    s.z := 0;
    s.q1 := 1;
    s.q2 := 0;
    s.q3 := 0;
    s.q4 := 0;
    IF SW_STREAM_POSE THEN
      p := CRobT(\TaskRef:=T_ROB1Id \Tool:=tSmartWeldTorch \WObj:=wobj0);
      s.flags := SW_JOINTS_HAS_POSE;
      s.x := p.trans.x;
      s.y := p.trans.y;
      s.z := p.trans.z;
      s.q1 := p.rot.q1;
      s.q2 := p.rot.q2;
      s.q3 := p.rot.q3;
      s.q4 := p.rot.q4;
    ENDIF
    SwPackJoints swTx, swTxSeq, s;
    SwSend;
    swSample := (swSample + 1) MOD 4294967296;
  ENDPROC

  ! -- buttons
  PROC SwButtonsReset()
    FOR i FROM 1 TO 2 DO
      swBtnRaw{i} := 0;
      swBtnStable{i} := 0;
      swBtnSince{i} := SwNowMs();
    ENDFOR
    IF swHaveUp swBtnRaw{1} := DInput(swDiUp);
    IF swHaveUp swBtnStable{1} := swBtnRaw{1};
    IF swHaveDown swBtnRaw{2} := DInput(swDiDown);
    IF swHaveDown swBtnStable{2} := swBtnRaw{2};
  ENDPROC

  PROC SwButtonsPoll()
    IF swHaveUp SwButtonPoll 1, SW_BTN_UP, DInput(swDiUp);
    IF swHaveDown SwButtonPoll 2, SW_BTN_DOWN, DInput(swDiDown);
  ENDPROC

  ! Debounce one button; on a stable change send the edge (thesis 3.1: up = lead-through, down = record).
  PROC SwButtonPoll(num idx, num code, num level)
    VAR dnum now;
    VAR SwButton b;
    now := SwNowMs();
    IF level <> swBtnRaw{idx} THEN
      swBtnRaw{idx} := level;
      swBtnSince{idx} := now;
    ELSEIF level <> swBtnStable{idx} AND now - swBtnSince{idx} >= SW_DEBOUNCE_MS THEN
      swBtnStable{idx} := level;
      IF swUp THEN
        b.button := code;
        b.pressed := level;
        b.edge_no := swEdgeNo;
        b.t_ms := SwWireMs();
        SwPackButton swTx, swTxSeq, b;
        SwSend;
        swEdgeNo := (swEdgeNo + 1) MOD 65536;
      ENDIF
    ENDIF
  ENDPROC

  ! -- light ring: the daemon's LIGHT shows the cell state (its state machine's colour per state); without
  ! a daemon the ring blinks red.
  PROC SwSetLight(num colour, num blink)
    VAR num r;
    VAR num g;
    VAR num b;
    SwColourRgb colour, r, g, b;
    IF swHaveLight THEN
      SetGO swGoRed, r * SW_LED_FULL;
      SetGO swGoGreen, g * SW_LED_FULL;
      SetGO swGoBlue, b * SW_LED_FULL;
    ENDIF
    IF swHavePeriod THEN
      IF blink = 1 THEN
        SetGO swGoPeriod, SW_LED_BLINK_PERIOD;
      ELSE
        SetGO swGoPeriod, 0;
      ENDIF
    ENDIF
  ENDPROC

  ! -- controller state
  PROC SwStateIfDue()
    VAR SwState s;
    VAR dnum now;
    now := SwNowMs();
    s.motors_on := 1;
    IF swHaveMotors s.motors_on := DOutput(swDoMotors);
    swMotorsOn := s.motors_on = 1;
    s.lead_through := 0;
    IF swLeadThroughOn s.lead_through := 1;
    TEST OpMode()
    CASE OP_AUTO:
      s.op_mode := SW_OPMODE_AUTO;
    CASE OP_MAN_PROG:
      s.op_mode := SW_OPMODE_MAN_PROG;
    CASE OP_MAN_TEST:
      s.op_mode := SW_OPMODE_MAN_TEST;
    DEFAULT:
      s.op_mode := SW_OPMODE_UNDEF;
    ENDTEST
    ! the motion program runs while its timer ticks (a stopped task runs no interrupts)
    IF swMotionTick <> swSeenTick THEN
      swSeenTick := swMotionTick;
      swSeenTickMs := now;
    ENDIF
    s.program_running := 0;
    IF now - swSeenTickMs < SW_TICK_STALE_MS s.program_running := 1;
    s.executing := 0;
    IF swExecuting s.executing := 1;
    s.moves_loaded := swMovesLoaded;
    s.t_ms := SwWireMs();
    IF swLastStateMs = 0 OR now - swLastStateMs >= 1000 OR SwStateChanged(s) THEN
      SwPackState swTx, swTxSeq, s;
      SwSend;
      swPrev := s;
      swLastStateMs := now;
    ENDIF
  ENDPROC

  FUNC bool SwStateChanged(SwState s)
    RETURN s.motors_on <> swPrev.motors_on OR s.lead_through <> swPrev.lead_through OR
      s.op_mode <> swPrev.op_mode OR s.program_running <> swPrev.program_running OR
      s.executing <> swPrev.executing OR s.moves_loaded <> swPrev.moves_loaded;
  ENDFUNC

  ! Map the configured signal names onto this task's signal variables. A name that is empty or not in
  ! the I/O configuration leaves that signal out (reported on the FlexPendant) instead of stopping the task.
  PROC SwAliasSignals()
    swAliasStep := 1;
    swHaveUp := SW_SIG_ASI_UP <> "";
    IF swHaveUp AliasIO SW_SIG_ASI_UP, swDiUp;
    swAliasStep := 2;
    swHaveDown := SW_SIG_ASI_DOWN <> "";
    IF swHaveDown AliasIO SW_SIG_ASI_DOWN, swDiDown;
    swAliasStep := 3;
    swHaveMotors := SW_SIG_MOTORS_ON <> "";
    IF swHaveMotors AliasIO SW_SIG_MOTORS_ON, swDoMotors;
    swAliasStep := 4;
    swHaveLight := SW_SIG_LED_RED <> "" AND SW_SIG_LED_GREEN <> "" AND SW_SIG_LED_BLUE <> "";
    IF swHaveLight AliasIO SW_SIG_LED_RED, swGoRed;
    IF swHaveLight AliasIO SW_SIG_LED_GREEN, swGoGreen;
    IF swHaveLight AliasIO SW_SIG_LED_BLUE, swGoBlue;
    swAliasStep := 5;
    swHavePeriod := SW_SIG_LED_PERIOD <> "";
    IF swHavePeriod AliasIO SW_SIG_LED_PERIOD, swGoPeriod;
  ERROR
    TEST swAliasStep
    CASE 1:
      swHaveUp := FALSE;
    CASE 2:
      swHaveDown := FALSE;
    CASE 3:
      swHaveMotors := FALSE;
    CASE 4:
      swHaveLight := FALSE;
    CASE 5:
      swHavePeriod := FALSE;
    ENDTEST
    TPWrite "SmartWeld: signal missing, step " \Num:=swAliasStep;
    SkipWarn;
    TRYNEXT;
  ENDPROC
ENDMODULE
