"""The RAPID side of the EGM position stream (rapid/SmartWeldEgm.mod): the setup sequence of ABB's manual, the
guard in SmartWeldConfig.sys, the exit paths, and the constants mirroring the daemon's config defaults.
rapidchecker runs on the module with every other RAPID file (tests/test_rapid.py::test_syntax_check_passes)."""

from __future__ import annotations

import re
from pathlib import Path

from smartweldd.config import Config

RAPID = Path(__file__).resolve().parents[1] / "rapid"
EGM = RAPID / "SmartWeldEgm.mod"


def _code(p: Path) -> str:
    return "\n".join(line.split("!", 1)[0] for line in p.read_text(encoding="ascii").splitlines())


def _proc(name: str) -> str:
    m = re.search(rf"PROC {name}\(\)(.*?)ENDPROC", _code(EGM), re.S)
    assert m, name
    return m.group(1)


def _const(name: str) -> str:
    m = re.search(rf"CONST \w+ {name} := (.*?);", (RAPID / "SmartWeldConfig.sys").read_text(encoding="ascii"))
    assert m, name
    return m.group(1)


def test_start_follows_abbs_position_stream_sequence() -> None:
    body, _, handler = _proc("SwEgmStart").partition("ERROR")
    steps = [s for s in ("SwEgmStop;", "EGMGetId swEgmId;", "EGMSetupUC ROB_1, swEgmId", "EGMStreamStart swEgmId")
             if s in body]
    assert steps == ["SwEgmStop;", "EGMGetId swEgmId;", "EGMSetupUC ROB_1, swEgmId", "EGMStreamStart swEgmId"]
    assert [body.index(s) for s in steps] == sorted(body.index(s) for s in steps)
    # streaming only: a joint setup, the configured device and rate; nothing that lets a sensor move the robot
    assert "SW_EGM_EXTCONFIG, SW_EGM_DEVICE \\Joint;" in body
    assert "\\SampleRate:=SW_EGM_SAMPLE_MS" in body
    assert not re.search(r"EGM(Act|Run|Move)", _code(EGM))
    assert "RETURN;" in handler and "swEgmOn := FALSE;" in handler  # a failed start leaves the program serving


def test_every_exit_path_stops_and_releases_the_stream() -> None:
    stop = _proc("SwEgmStop").partition("ERROR")[0]
    assert stop.index("EGMStreamStop swEgmId;") < stop.index("EGMReset swEgmId;")
    assert "IF SW_EGM_STREAM AND NOT swEgmOn SwEgmStart;" in _proc("SwEgmOnStart")
    readme = (RAPID / "README.md").read_text(encoding="utf-8")
    # the event routines the integrator configures, named in the README's controller configuration
    lines = [line for line in readme.splitlines() if "Event Routine" in line]
    assert lines and all(re.search(rf"\b{ev}\b", lines[0]) for ev in ("SwEgmStop", "STOP", "QSTOP", "RESET"))
    assert re.search(r"`SwEgmOnStart` for START and\s+RESTART", readme)


def test_the_motion_task_starts_it_only_when_configured_and_late_bound() -> None:
    motion = _code(RAPID / "SmartWeldMotion.mod")
    init = re.search(r"PROC SwMotionInit\(\)(.*?)ENDPROC", motion, re.S)
    assert init and re.search(r'IF SW_EGM_STREAM THEN\s+%"SwEgmStart"%;\s+ENDIF', init.group(1))
    # no EGM instruction outside SmartWeldEgm.mod: without the option the rest must still load
    for p in RAPID.glob("*.[ms][oy][ds]"):
        if p != EGM:
            assert not re.search(r"\bEGM[A-Z]\w*", _code(p)), p.name


def test_config_mirrors_the_daemon_defaults() -> None:
    link = Config().link
    assert (_const("SW_EGM_STREAM") == "TRUE") == (link.stream == "egm")
    assert int(_const("SW_EGM_SAMPLE_MS")) == link.egm_period_ms == 4  # 250 Hz
