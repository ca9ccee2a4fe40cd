"""``smartweldd watch``: the pure rendering and key handling, then the HMI against a fake daemon over real
Zenoh on loopback (in-process, and as a real ``smartweldd watch`` process fed on stdin)."""

from __future__ import annotations

import asyncio
import contextlib
import io
import json
import socket
import sys
from collections.abc import AsyncIterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from smartweldd.adapters.zenoh_api import ClientEvent, ZenohApi, ZenohClient
from smartweldd.api.models import (
    Command,
    ErrorInfo,
    ErrorReply,
    ExecuteRequest,
    GetMovelistRequest,
    LivePath,
    MoveListMsg,
    Progress,
    Reply,
    ReprocessRequest,
    SetPatternRequest,
    Status,
)
from smartweldd.cli import main
from smartweldd.commands.watch import (
    HELP,
    WatchState,
    apply_answer,
    apply_event,
    event_line,
    interpret,
    progress_bar,
    render,
    watch,
)
from smartweldd.config import ZenohConfig
from smartweldd.errors import StateError

T0 = datetime(2026, 12, 14, 5, 0, 0, tzinfo=UTC)
MSG = MoveListMsg.model_validate(MoveListMsg.EXAMPLE)
PATTERN = Path(__file__).parent / "data" / "bench" / "c001_slot" / "pattern.json"


def status(state: str = "idle", **kw: object) -> Status:
    return Status(cell_id="cell1", state=state, since=T0, stamp=T0, controller_link="up", **kw)


def ev(payload: object = None, topic: str = "status", **kw: object) -> ClientEvent:
    return ClientEvent(topic, "cell1", payload=payload, **kw)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------------ pure

def test_progress_bar() -> None:
    assert progress_bar(0.5, 10) == "[#####-----]  50%"
    assert progress_bar(1.7, 4) == "[####] 100%"
    assert progress_bar(-1, 4) == "[----]   0%"


def test_render_before_anything_arrived() -> None:
    text = render(WatchState("cell1"), now=T0)
    assert "smartweld/cell1 - daemon unknown" in text and "(no status yet)" in text
    assert "move list: none" in text and text.endswith(HELP)


def test_render_executing_shows_progress_and_the_move_list() -> None:
    s = WatchState("cell1")
    apply_event(s, ev(alive=True, topic="alive"), now=T0)
    apply_event(s, ev(status("executing", demo_id="d1", age_s=2.0, has_movelist=True)), now=T0)
    apply_event(s, ev(MSG, "movelist"), now=T0)
    apply_event(s, ev(Progress(demo_id="d1", move=2, moves=4, workpiece=1, workpieces=2, kind="MoveL"),
                      "progress"), now=T0)
    text = render(s, now=T0 + timedelta(seconds=1.5))
    assert "daemon running" in text
    assert "state: EXECUTING for 3.5 s   controller link: up   demo: d1" in text
    assert "progress: [" + "#" * 15 + "-" * 15 + "]  50%  move 2/4  workpiece 1/2  MoveL weld" in text
    assert "3 moves on 1 workpiece(s), 8.2 mm/s, cw" in text
    assert "   2  MoveL  weld       1    520.0      0.0    200.0" in text
    assert "STALE" not in text


def test_render_flags_a_silent_cell_and_a_gone_daemon_and_errors() -> None:
    s = WatchState("cell1")
    err = ErrorInfo(code="link", reason="controller lost while executing")
    apply_event(s, ev(status("fault", last_error=err)), now=T0)
    apply_event(s, ev(alive=False, topic="alive"))
    text = render(s, now=T0 + timedelta(seconds=10))
    assert "daemon GONE" in text and "STALE: no status for 10 s" in text
    assert "last error: [link] controller lost while executing" in text


def test_render_truncates_long_move_lists() -> None:
    body = MSG.movelist_dict()
    body["moves"] = body["moves"][1:2] * 40
    s = WatchState("cell1", movelist=MoveListMsg.model_validate({"demo_id": "d", "movelist": body}))
    text = render(s, now=T0)
    assert "40 moves" in text and "... and 24 more" in text and "  16  MoveL" in text


def test_live_path_is_counted_per_demo() -> None:
    s = WatchState("cell1")
    apply_event(s, ev(status("recording", demo_id="d1")), now=T0)
    pts = [{"t_s": 0.1 * i, "pos_mm": [500.0 + i, 0.0, 200.0]} for i in range(3)]
    apply_event(s, ev(LivePath(demo_id="d1", seq=0, points=pts), "path"))
    apply_event(s, ev(LivePath(demo_id="d1", seq=1, points=pts[:1]), "path"))
    assert "path: 4 points, TCP at (500.0, 0.0, 200.0) mm" in render(s, now=T0)
    apply_event(s, ev(LivePath(demo_id="d2", seq=0, points=pts[:2]), "path"))
    assert s.path_points == 2 and event_line(ev(LivePath(demo_id="d2", seq=0, points=pts), "path")) is None


def test_an_older_status_does_not_overwrite_a_newer_one() -> None:
    s = WatchState("cell1")
    apply_event(s, ev(status("ready").model_copy(update={"stamp": T0 + timedelta(seconds=2)})))
    apply_event(s, ev(status("processing")))
    assert s.status is not None and s.status.state == "ready"


def test_execute_asks_for_confirmation() -> None:
    s = WatchState("cell1", movelist=MSG)
    assert interpret(s, "x") is None and s.confirm_pending
    assert "execute 3 moves of demo 20261214T050351Z on 1 workpiece(s)? [y/n]" in render(s, now=T0)
    assert interpret(s, "y") == ("execute", {"confirm": True}) and not s.confirm_pending
    assert interpret(s, "execute") is None
    assert interpret(s, "n") is None and s.message == "execute cancelled"
    assert interpret(s, "x") is None
    assert interpret(s, "a") is None and s.message == "execute cancelled"  # any other key cancels


@pytest.mark.parametrize(("text", "action"), [
    ("a", ("abort", {})), ("h", ("home", {})), ("d", ("discard", {})), ("r", ("reprocess", {})),
    ("s", ("get_status", {})), ("m", ("get_movelist", {})), ("q", "quit"), ("quit\n", "quit"),
    ("reprocess fit_tol_mm=0.5 corner_min_deg=25", ("reprocess", {"params": {"fit_tol_mm": 0.5,
                                                                             "corner_min_deg": 25.0}})),
    ("pattern p.json", ("pattern", {"file": "p.json"})), ("", None),
])
def test_keys_and_lines(text: str, action: object) -> None:
    assert interpret(WatchState("cell1"), text) == action


@pytest.mark.parametrize(("text", "words"), [
    ("z", "unknown key 'z'"), ("reprocess fit_tol_mm", "key=number"), ("reprocess a=b", "key=number"),
    ("pattern", "usage"), ("?", "x execute"),
])
def test_bad_keys_explain(text: str, words: str) -> None:
    s = WatchState("cell1")
    assert interpret(s, text) is None and words in s.message


def test_answers_update_the_state() -> None:
    s = WatchState("cell1")
    line = apply_answer(s, json.loads(Reply(command="get_movelist", movelist=MSG).to_json_bytes()))
    assert line == "[reply] get_movelist: ok" and s.movelist == MSG
    line = apply_answer(s, json.loads(Reply(command="home", message="homing", status=status("homing"))
                                      .to_json_bytes()))
    assert line == "[reply] home: ok - homing" and s.status is not None and s.status.state == "homing"
    err = ErrorReply(command="execute", error=ErrorInfo(code="rejected", reason="not ready", state="idle"))
    assert apply_answer(s, json.loads(err.to_json_bytes())) == "[error] execute refused [rejected]: not ready"
    assert "unreadable" in apply_answer(s, {"ok": True})


# ------------------------------------------------------------------------------------- over real Zenoh

def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class FakeDaemon:
    """A cell in state ready with one move list: executes once, then refuses (as the state machine does)."""

    def __init__(self) -> None:
        self.state = "ready"
        self.received: list[Command] = []
        self.arrived = asyncio.Event()

    async def __call__(self, cmd: Command) -> Reply:
        self.received.append(cmd)
        self.arrived.set()
        if isinstance(cmd, ExecuteRequest):
            if self.state != "ready":
                raise StateError(self.state, "execute", "no move list waiting for confirmation")
            self.state = "executing"
        if isinstance(cmd, GetMovelistRequest):
            return Reply(command=cmd.NAME, movelist=MSG)
        return Reply(command=cmd.NAME, status=status(self.state).model_copy(
            update={"stamp": datetime.now(UTC)}))


class Screen(io.StringIO):
    """stdout for the HMI that can be awaited for a piece of text."""

    def __init__(self) -> None:
        super().__init__()
        self.written = asyncio.Event()

    def write(self, text: str) -> int:
        self.written.set()
        return super().write(text)

    async def shows(self, needle: str) -> None:
        while True:
            self.written.clear()
            if needle in self.getvalue():
                return
            await self.written.wait()


async def wait_commands(daemon: FakeDaemon, n: int) -> None:
    while True:
        daemon.arrived.clear()
        if len(daemon.received) >= n:
            return
        await daemon.arrived.wait()


async def lines(q: asyncio.Queue[str | None]) -> AsyncIterator[str]:
    while (item := await q.get()) is not None:
        yield item


async def test_watch_drives_a_cell_over_zenoh() -> None:
    port = free_port()
    daemon = FakeDaemon()
    cfg = ZenohConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"], status_heartbeat_s=0.2)
    out = Screen()
    keys: asyncio.Queue[str | None] = asyncio.Queue()
    async with ZenohApi(cfg, "cell1", daemon) as api, \
            ZenohClient([f"tcp/127.0.0.1:{port}"], cell_id="cell1", timeout_s=3.0) as client:
        api.publish_status(status("ready", demo_id="d1", has_movelist=True))
        task = asyncio.create_task(watch(client, lines(keys), out, screen=False, cell_id="cell1"))
        for k in ["x", "y", "x", "y", "reprocess fit_tol_mm=0.5", f"pattern {PATTERN}", "s"]:
            keys.put_nowait(k)
        async with asyncio.timeout(5):
            await wait_commands(daemon, 5 + 2)  # + the get_status/get_movelist of a late-joining HMI
            await out.shows("state: EXECUTING")  # the full render printed for "s"
        api.publish_progress(Progress(demo_id="d1", move=3, moves=6, workpiece=2, workpieces=2, kind="MoveC"))
        async with asyncio.timeout(5):
            await out.shows("[progress]")
        keys.put_nowait("q")
        state = await asyncio.wait_for(task, 5)
    text = out.getvalue()
    kinds = [type(c) for c in daemon.received[2:]]
    assert kinds == [ExecuteRequest, ExecuteRequest, ReprocessRequest, SetPatternRequest,
                     type(daemon.received[0])]
    assert daemon.received[4] == ReprocessRequest(params={"fit_tol_mm": 0.5})
    assert len(daemon.received[5].workpieces) == 3  # type: ignore[union-attr]
    assert "execute 3 moves of demo 20261214T050351Z on 1 workpiece(s)? [y/n]" in text
    assert "[reply] execute: ok" in text
    assert "[error] execute refused [rejected]: 'execute' rejected in state 'executing'" in text
    assert "[alive] cell1 up" in text and "[progress] move 3/6 workpiece 2/2 MoveC" in text
    assert "state: EXECUTING" in text  # the full render printed for "s"
    assert state.movelist == MSG


async def test_watch_cli_as_a_process_on_piped_stdin() -> None:
    port = free_port()
    daemon = FakeDaemon()
    cfg = ZenohConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"])
    async with ZenohApi(cfg, "cell1", daemon) as api:
        api.publish_status(status("ready"))
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "smartweldd.cli", "watch", "--connect", f"tcp/127.0.0.1:{port}",
            "--cell", "cell1", stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE)
        stdout, stderr = await asyncio.wait_for(proc.communicate(b"x\ny\nh\nq\n"), 20)
    assert proc.returncode == 0, stderr.decode()
    text = stdout.decode()
    assert "[reply] execute: ok" in text and "[reply] home: ok" in text
    assert [c.NAME for c in daemon.received] == ["get_status", "get_movelist", "execute", "home"]


def test_watch_cli_without_a_daemon_exits_with_a_link_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["watch", "--connect", f"tcp/127.0.0.1:{free_port()}"]) == 4
    assert "cannot open the Zenoh session" in capsys.readouterr().err


async def test_watch_on_a_terminal_reacts_to_single_keys() -> None:
    """On a tty the keys act without Enter and the screen is redrawn (ANSI clear + full render)."""
    import os
    import pty

    port = free_port()
    daemon = FakeDaemon()
    cfg = ZenohConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"])
    master, slave = pty.openpty()
    try:
        async with ZenohApi(cfg, "cell1", daemon) as api:
            api.publish_status(status("ready"))
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "smartweldd.cli", "watch", "--connect", f"tcp/127.0.0.1:{port}",
                stdin=slave, stdout=slave, stderr=asyncio.subprocess.PIPE)
            try:
                await asyncio.wait_for(wait_commands(daemon, 2), 20)  # started: asked for status, move list
                os.write(master, b"h")
                await asyncio.wait_for(wait_commands(daemon, 3), 5)
                os.write(master, b"q")
                _, stderr = await asyncio.wait_for(proc.communicate(), 10)
            finally:
                if proc.returncode is None:
                    proc.kill()
                    await proc.wait()
        os.close(slave)
        slave = -1
        screen = b""
        with contextlib.suppress(OSError):  # EIO once the child's side is closed
            while chunk := os.read(master, 65536):
                screen += chunk
    finally:
        os.close(master)
        if slave >= 0:
            os.close(slave)
    assert proc.returncode == 0, stderr.decode()
    assert [c.NAME for c in daemon.received] == ["get_status", "get_movelist", "home"]
    text = screen.decode("utf-8", "replace")
    assert "\x1b[H\x1b[2J" in text and "> home: ok" in text and HELP in text
