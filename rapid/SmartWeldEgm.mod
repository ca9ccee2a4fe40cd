MODULE SmartWeldEgm
  ! The EGM position stream (daemon: link.stream = "egm"): the motion task makes the controller send the
  ! robot's joints and TCP pose as one EgmRobot UDP datagram every SW_EGM_SAMPLE_MS (4 ms = 250 Hz) to the
  ! UdpUc device SW_EGM_DEVICE, while the ordinary moves of SmartWeldMotion.mod run. Position feedback only:
  ! \Joint is a setup for streaming, no EGMAct*/EGMRun* follows, so nothing the sensor sends can move the
  ! robot, and the daemon sends nothing back.
  !
  ! The sequence is ABB's "EGM position stream" (Application manual Externally Guided Motion, RobotWare 7,
  ! 3HAC073318-001: EGMGetId, EGMSetupUC, EGMStreamStart \SampleRate, EGMStreamStop, EGMReset); public RAPID
  ! does it the same way (rpiRobotics abb_robot_client test/rapid/Module1.mod, StartEGMStreaming).
  !
  ! Load this module in T_ROB1 only when SW_EGM_STREAM is TRUE and the controller has the RobotWare option
  ! Externally Guided Motion: its instructions do not link without the option. SmartWeldMotion.mod calls it
  ! late-bound (%"SwEgmStart"%), so the rest of the program loads and runs on a controller without it.
  VAR egmident swEgmId;
  VAR bool swEgmOn := FALSE;

  ! Start the stream; called from SwMotionInit at every start of main. After ExitCycle main starts again
  ! with every variable kept and the old stream may still run: stop and release it first.
  PROC SwEgmStart()
    SwEgmStop;
    EGMGetId swEgmId;
    EGMSetupUC ROB_1, swEgmId, SW_EGM_EXTCONFIG, SW_EGM_DEVICE \Joint;
    EGMStreamStart swEgmId \SampleRate:=SW_EGM_SAMPLE_MS;
    swEgmOn := TRUE;
  ERROR
    ! no EGM (device missing, option absent, identity in use): the program serves on, and the daemon, which
    ! gets no datagram, reports the link as faulted with "no EGM datagram" instead of recording nothing
    TPWrite "SmartWeld EGM: the position stream did not start, error " \Num:=ERRNO;
    swEgmOn := FALSE;
    SkipWarn;
    RETURN;
  ENDPROC

  ! Stop the stream and release the identity; on every exit path: before a new start (ExitCycle), and as the
  ! STOP, QSTOP and RESET event routine of T_ROB1 (rapid/README.md, "EGM position stream").
  PROC SwEgmStop()
    IF swEgmOn THEN
      EGMStreamStop swEgmId;
      swEgmOn := FALSE;
    ENDIF
    EGMReset swEgmId;
  ERROR
    ! an identity never taken cannot be reset: nothing to release
    SkipWarn;
    RETURN;
  ENDPROC

  ! The START and RESTART event routine: a program stopped and started again with the program pointer where it
  ! was does not pass main, so the stream the STOP event ended is started here.
  PROC SwEgmOnStart()
    IF SW_EGM_STREAM AND NOT swEgmOn SwEgmStart;
  ENDPROC
ENDMODULE
