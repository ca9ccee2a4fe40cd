"""The Zenoh HMI API over real Zenoh sessions on loopback: a router-mode ZenohApi listening on
tcp/127.0.0.1:<free port>, clients connecting with multicast scouting off and no listen endpoints."""

from __future__ import annotations

import asyncio
import queue
import socket
import statistics
import subprocess
import sys
import textwrap
import time
from collections.abc import AsyncIterator
from datetime import UTC, datetime

import pytest
import zenoh

from smartweldd.adapters.zenoh_api import (
    ApiError,
    ClientEvent,
    ZenohApi,
    ZenohClient,
    session_config,
)
from smartweldd.api.keys import CellKeys
from smartweldd.api.models import (
    COMMANDS,
    Command,
    ErrorReply,
    ExecuteRequest,
    GetMovelistRequest,
    GetStatusRequest,
    MoveListMsg,
    Progress,
    Reply,
    ReprocessRequest,
    SetPatternRequest,
    Status,
)
from smartweldd.config import ZenohConfig
from smartweldd.errors import BadInputError, StateError
from smartweldd.movelist import MoveList

TIMEOUT = 5.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def status(cell: str = "cell1", state: str = "idle", **kw: object) -> Status:
    return Status(cell_id=cell, state=state, since=datetime.now(UTC), controller_link="up", **kw)


class FakeCell:
    """The daemon side in miniature: answers every command, rejects execute unless ready (as a StateError,
    like the real state machine), and remembers what it was asked."""

    def __init__(self, cell: str) -> None:
        self.cell = cell
        self.state = "idle"
        self.received: list[Command] = []
        self.movelist: MoveListMsg | None = None

    async def __call__(self, cmd: Command) -> Reply | ErrorReply:
        self.received.append(cmd)
        await asyncio.sleep(0)  # a real handler awaits; prove the bridge runs it on the loop
        if isinstance(cmd, ExecuteRequest) and self.state != "ready":
            raise StateError(self.state, "execute", "no move list to execute")
        if isinstance(cmd, GetMovelistRequest):
            return Reply(command=cmd.NAME, movelist=self.movelist)
        return Reply(command=cmd.NAME, message=f"{cmd.NAME} done by {self.cell}",
                     status=status(self.cell, self.state))


def api_cfg(port: int, **kw: object) -> ZenohConfig:
    return ZenohConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False,
                       **kw)  # type: ignore[arg-type]


Cell = tuple[ZenohApi, FakeCell, int]


@pytest.fixture
async def cell() -> AsyncIterator[Cell]:
    port = free_port()
    fake = FakeCell("cell1")
    async with ZenohApi(api_cfg(port, status_heartbeat_s=0.2), "cell1", fake) as api:
        yield api, fake, port


def client(port: int, cell_id: str = "cell1", **kw: object) -> ZenohClient:
    return ZenohClient([f"tcp/127.0.0.1:{port}"], cell_id=cell_id, timeout_s=TIMEOUT, **kw)  # type: ignore[arg-type]


async def wait_topic(c: ZenohClient, topic: str) -> ClientEvent:
    return await c.next_event(topics=[topic], timeout_s=TIMEOUT)


async def test_status_is_published_and_repeated_by_the_heartbeat(cell: Cell) -> None:
    api, _, port = cell
    async with client(port) as c:
        await wait_topic(c, "alive")
        st = status(state="recording", demo_id="d1")
        api.publish_status(st)
        first = (await wait_topic(c, "status")).payload
        assert isinstance(first, Status)
        assert (first.state, first.demo_id, first.cell_id) == ("recording", "d1", "cell1")
        assert first.since == st.since
        beat = (await wait_topic(c, "status")).payload  # the heartbeat, 0.2 s later
        assert isinstance(beat, Status)
        assert beat.state == "recording" and beat.stamp > first.stamp and beat.age_s >= 0.15


async def test_payloads_carry_the_schema_in_their_encoding(cell: Cell) -> None:
    api, _, port = cell
    got: asyncio.Queue[str] = asyncio.Queue()
    loop = asyncio.get_running_loop()
    conf = session_config("client", connect=[f"tcp/127.0.0.1:{port}"])
    with zenoh.open(conf) as raw:
        sub = raw.declare_subscriber(
            "smartweld/cell1/*",
            zenoh.handlers.Callback(lambda s: loop.call_soon_threadsafe(got.put_nowait, str(s.encoding)),
                                    indirect=False))
        assert await api.wait_for_subscriber("progress", timeout_s=TIMEOUT)  # Zenoh's matching listener
        api.publish_progress(Progress(demo_id="d", move=1, moves=3, workpiece=1, workpieces=1, kind="MoveJ"))
        async with asyncio.timeout(TIMEOUT):
            assert await got.get() == "application/json;smartweld.Progress/1"
        sub.undeclare()


async def test_wait_for_subscriber_sees_an_hmi_arrive(cell: Cell) -> None:
    api, _, port = cell
    assert await api.wait_for_subscriber("status", timeout_s=0.1) is False
    waiter = asyncio.create_task(api.wait_for_subscriber("movelist", timeout_s=TIMEOUT))
    await asyncio.sleep(0.05)  # time passing with no HMI: the waiter must not return on its own
    assert not waiter.done()
    async with client(port):
        assert await waiter is True
        assert await api.wait_for_subscriber("progress", timeout_s=0.5) is True  # already there


async def test_movelist_round_trips_exactly() -> None:
    port = free_port()
    ml = MoveListMsg.model_validate(MoveListMsg.EXAMPLE).to_movelist()
    ml = MoveList(ml.speed_mm_s, ml.direction, ml.home_joints_deg, ml.moves, {"source": "c001_slot.csv"})
    async with ZenohApi(api_cfg(port), "cell1", FakeCell("cell1")) as api, client(port) as c:
        await wait_topic(c, "alive")
        api.publish_movelist(ml, demo_id="d7")
        msg = (await wait_topic(c, "movelist")).payload
        assert isinstance(msg, MoveListMsg) and msg.demo_id == "d7"
        assert msg.movelist_dict() == ml.to_dict()  # extras included, nothing added (no "via": null)
        assert msg.to_movelist() == ml


@pytest.mark.parametrize("name", list(COMMANDS))
async def test_each_command_round_trips(cell: Cell, name: str) -> None:
    api, fake, port = cell
    fake.state = "ready"
    model = COMMANDS[name]
    async with client(port, subscribe=False) as c:
        answer = await c.command(name, model.EXAMPLE)
    assert answer["ok"] is True and answer["command"] == name
    assert type(fake.received[-1]) is model
    if name == "get_movelist":
        assert answer["movelist"] is None
    else:
        assert answer["status"]["cell_id"] == "cell1" and answer["message"] == f"{name} done by cell1"
    assert api.commands_handled == 1


async def test_parameters_reach_the_handler(cell: Cell) -> None:
    _, fake, port = cell
    fake.movelist = MoveListMsg.model_validate(MoveListMsg.EXAMPLE)
    async with client(port, subscribe=False) as c:
        await c.command("reprocess", ReprocessRequest(params={"fit_tol_mm": 0.5}))
        await c.command("set_pattern", {"workpieces": [{"x_mm": 1, "y_mm": 2.5, "rz_deg": -90}]})
        answer = await c.command("get_movelist")
    rep, pat = fake.received[:2]
    assert isinstance(rep, ReprocessRequest) and rep.params == {"fit_tol_mm": 0.5}
    assert isinstance(pat, SetPatternRequest)
    assert (pat.workpieces[0].y_mm, pat.workpieces[0].rz_deg) == (2.5, -90)
    assert MoveListMsg.model_validate(answer["movelist"]) == fake.movelist


@pytest.mark.parametrize(("name", "payload", "field", "words"), [
    ("execute", {}, "confirm", "required field missing"),
    ("execute", {"confirm": False}, "confirm", "Input should be True"),
    ("execute", {"confirm": True, "force": 1}, "force", "unknown field"),
    ("set_pattern", {"workpieces": [{"x_mm": 0, "y_mm": "left", "rz_deg": 0}]}, "workpieces.0.y_mm",
     "valid number"),
    ("set_pattern", {"workpieces": []}, "workpieces", "at least 1"),
    ("reprocess", {"params": {"fit_tol_mm": "big"}}, "params.fit_tol_mm", "valid number"),
    ("reprocess", "{not json", None, "not valid JSON"),
    ("abort", "[1, 2]", None, "must be a JSON object"),
])
async def test_invalid_payload_gets_a_json_error_naming_the_field(
        cell: Cell, name: str, payload: object, field: str | None, words: str) -> None:
    _, fake, port = cell
    async with client(port, subscribe=False) as c:
        answer = await c.command(name, payload)  # type: ignore[arg-type]
    err = ErrorReply.model_validate(answer)
    assert err.command == name and err.error.code == "invalid_request"
    assert err.error.field == field and words in err.error.reason
    assert fake.received == []  # the handler never saw it


async def test_state_error_becomes_a_rejected_reply_with_its_reason(cell: Cell) -> None:
    _, fake, port = cell
    async with client(port, subscribe=False) as c:
        answer = await c.command("execute", {"confirm": True})
    assert answer["ok"] is False and answer["error"]["code"] == "rejected"
    assert "no move list to execute" in answer["error"]["reason"] and answer["error"]["state"] == "idle"
    assert isinstance(fake.received[0], ExecuteRequest)


async def test_handler_crash_and_slowness_are_answered_not_hung() -> None:
    port = free_port()

    async def handler(cmd: Command) -> Reply:
        if isinstance(cmd, GetStatusRequest):
            await asyncio.sleep(10)  # a handler that is slow: simulated work past the command timeout
        raise KeyError("boom")

    async with ZenohApi(api_cfg(port, command_timeout_s=0.2), "cell1", handler), \
            client(port, subscribe=False) as c:
        crashed = await c.command("home")
        t0 = time.perf_counter()
        slow = await c.command("get_status")
        waited = time.perf_counter() - t0
    assert crashed["error"]["code"] == "internal" and "KeyError" in crashed["error"]["reason"]
    assert slow["error"]["code"] == "timeout" and waited < 2.0


async def test_liveliness_put_on_open_and_delete_on_close() -> None:
    # a plain router stands in for the plant router, so the client outlives the daemon and can see it go
    port = free_port()
    with zenoh.open(session_config("router", listen=[f"tcp/127.0.0.1:{port}"])):
        async with client(port) as c:
            cfg = ZenohConfig(mode="peer", listen=[], connect=[f"tcp/127.0.0.1:{port}"])
            async with ZenohApi(cfg, "cell1", FakeCell("cell1")):
                up = await wait_topic(c, "alive")
                assert (up.cell_id, up.alive) == ("cell1", True)
            t0 = time.perf_counter()
            down = await wait_topic(c, "alive")
            assert (down.cell_id, down.alive) == ("cell1", False)
            assert time.perf_counter() - t0 < 1.0  # a clean close, not the 10 s lease


async def test_two_cells_on_one_network_do_not_interfere() -> None:
    port = free_port()
    a, b = FakeCell("cellA"), FakeCell("cellB")
    cfg_b = ZenohConfig(mode="peer", listen=[], connect=[f"tcp/127.0.0.1:{port}"])
    async with ZenohApi(api_cfg(port), "cellA", a) as api_a, ZenohApi(cfg_b, "cellB", b) as api_b, \
            client(port, cell_id="*") as every, client(port, cell_id="cellB") as only_b:
        alive = set()
        while alive != {"cellA", "cellB"}:
            alive.add((await every.next_event(topics=["alive"], timeout_s=TIMEOUT)).cell_id)
        await only_b.next_event(topics=["alive"], timeout_s=TIMEOUT)
        api_a.publish_status(status("cellA", "recording"))
        api_b.publish_status(status("cellB", "ready"))
        seen = {}
        while len(seen) < 2:
            ev = await every.next_event(topics=["status"], timeout_s=TIMEOUT)
            seen[ev.cell_id] = ev.payload.state  # type: ignore[union-attr]
        assert seen == {"cellA": "recording", "cellB": "ready"}
        ev = await only_b.next_event(topics=["status"], timeout_s=TIMEOUT)
        assert ev.cell_id == "cellB"
        api_a.publish_status(status("cellA", "idle"))
        with pytest.raises(TimeoutError):  # cellA's traffic never reaches a client of cellB
            await only_b.next_event(topics=["status"], timeout_s=0.3)
        answer = await every.command("home", cell_id="cellB")
        assert answer["message"] == "home done by cellB"
        assert len(b.received) == 1 and a.received == []
        with pytest.raises(ValueError, match="cellB"):  # the API refuses another cell's status
            api_a.publish_status(status("cellB"))


async def test_path_is_published_as_given_and_numbered(cell: Cell) -> None:
    api, _, port = cell  # the recorder decimates (test_daemon_parts); the API publishes what it gets
    async with client(port) as c:
        await wait_topic(c, "alive")
        sent = sum(api.publish_path(i / 10, (500.0 + i, 0.0, 200.0), demo_id="d1") for i in range(20))
        points: list[float] = []
        seqs = []
        while len(points) < sent:
            ev = (await wait_topic(c, "path")).payload
            seqs.append(ev.seq)  # type: ignore[union-attr]
            points += [p.t_s for p in ev.points]  # type: ignore[union-attr]
        assert sent == 20 and seqs == list(range(20))
        assert points[:3] == pytest.approx([0.0, 0.1, 0.2])
        # a batch, and a new demo restarts the numbering
        assert api.publish_path([0.0, 0.05, 0.1, 0.15], [(1, 2, 3)] * 4, demo_id="d2") == 4
        ev = (await wait_topic(c, "path")).payload
        assert ev.demo_id == "d2" and ev.seq == 0 and len(ev.points) == 4  # type: ignore[union-attr]


async def test_bad_network_config_fails_with_the_endpoint() -> None:
    port = free_port()
    async with ZenohApi(api_cfg(port), "cell1", FakeCell("cell1")):
        with pytest.raises(ApiError, match=str(port)):  # the port is taken
            async with ZenohApi(api_cfg(port), "cell2", FakeCell("cell2")):
                pass
    with pytest.raises(ApiError, match="connect"):  # a client with no router to reach
        async with ZenohClient([f"tcp/127.0.0.1:{free_port()}"]):
            pass
    with pytest.raises(BadInputError, match=r"zenoh\.prefix"):
        ZenohApi(ZenohConfig(prefix="/smartweld"), "cell1", FakeCell("cell1"))
    with pytest.raises(BadInputError, match="cell id"):
        ZenohApi(ZenohConfig(), "cell/1", FakeCell("x"))


async def test_a_second_daemon_for_the_same_cell_is_reported_not_fatal(cell: Cell) -> None:
    # issue 12: a squatter holding the cell's token first made the daemon exit with 4; now it is reported
    first, _, port = cell
    for mode in ("client", "peer"):
        cfg = ZenohConfig(mode=mode, listen=[], connect=[f"tcp/127.0.0.1:{port}"])  # type: ignore[arg-type]
        async with ZenohApi(cfg, "cell1", FakeCell("twin")) as twin:
            # each sees the other's queryables (a matching listener); the twin usually also sees the token
            # (the start-up check can race the network in peer mode, the queryables cannot be missed)
            await twin.wait_for_alert("another session holds smartweld/cell1/alive",
                                      "a foreign session answers smartweld/cell1/cmd/")
            await first.wait_for_alert("a foreign session answers smartweld/cell1/cmd/")
    async with client(port) as c:  # the first daemon is untouched
        assert (await c.command("home"))["ok"] is True


async def test_command_without_a_daemon_times_out_clearly(cell: Cell) -> None:
    _, _, port = cell
    async with client(port, cell_id="nobody", subscribe=False) as c:
        with pytest.raises(ApiError, match="no answer from smartweld/nobody/cmd/home"):
            await c.command("home", timeout_s=0.2)
        with pytest.raises(BadInputError, match="unknown command"):
            await c.command("weld_faster")


def test_sessions_close_and_the_process_exits() -> None:
    """A process that uses both sides and returns must exit promptly (Zenoh callbacks can block exit
    when sessions are left open)."""
    port = free_port()
    code = textwrap.dedent(f"""
        import asyncio
        from datetime import UTC, datetime
        from smartweldd.adapters.zenoh_api import ZenohApi, ZenohClient
        from smartweldd.api.models import Reply, Status
        from smartweldd.config import ZenohConfig
        async def handler(cmd):
            return Reply(command=cmd.NAME)
        async def main():
            cfg = ZenohConfig(mode="router", listen=["tcp/127.0.0.1:{port}"], status_heartbeat_s=0.05)
            async with ZenohApi(cfg, "cell1", handler) as api, ZenohClient(["tcp/127.0.0.1:{port}"]) as c:
                api.publish_status(Status(cell_id="cell1", state="idle", since=datetime.now(UTC),
                                          controller_link="up"))
                await c.next_event(topics=["status"], timeout_s=5)
                print((await c.command("abort"))["ok"])
        asyncio.run(main())
    """)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=20)
    assert out.returncode == 0, out.stderr
    assert "True" in out.stdout.splitlines()  # (structlog prints to stdout when unconfigured)
    assert time.perf_counter() - t0 < 10


async def test_loopback_latency(cell: Cell) -> None:
    """put -> client callback and get -> reply on loopback (median); printed with ``pytest -s``."""
    api, _, port = cell
    arrivals: queue.SimpleQueue[float] = queue.SimpleQueue()  # filled on Zenoh's thread
    conf = session_config("client", connect=[f"tcp/127.0.0.1:{port}"])
    with zenoh.open(conf) as raw:
        sub = raw.declare_subscriber(CellKeys("smartweld", "cell1").progress, zenoh.handlers.Callback(
            lambda s: arrivals.put(time.perf_counter()), indirect=False))
        assert await api.wait_for_subscriber("progress", timeout_s=TIMEOUT)  # Zenoh's matching listener
        put_ms = []
        for i in range(200):
            p = Progress(demo_id="d", move=i % 10 + 1, moves=10, workpiece=1, workpieces=1, kind="MoveL")
            t0 = time.perf_counter()
            api.publish_progress(p)
            put_ms.append((arrivals.get(timeout=TIMEOUT) - t0) * 1e3)  # blocks the loop: nothing else runs
        sub.undeclare()
    async with client(port) as c:
        await wait_topic(c, "alive")
        event_ms = []  # put -> validated ClientEvent on the client's event loop
        for i in range(200):
            p = Progress(demo_id="d", move=i % 10 + 1, moves=10, workpiece=1, workpieces=1, kind="MoveL")
            t0 = time.perf_counter()
            api.publish_progress(p)
            await wait_topic(c, "progress")
            event_ms.append((time.perf_counter() - t0) * 1e3)
        get_ms = []  # command -> answer dict, through both asyncio bridges, pydantic and the handler
        for _ in range(200):
            t0 = time.perf_counter()
            await c.command("get_status")
            get_ms.append((time.perf_counter() - t0) * 1e3)
    put_med, event_med, get_med = (statistics.median(x) for x in (put_ms, event_ms, get_ms))
    print(f"\nloopback medians: put->Zenoh callback {put_med:.3f} ms, put->asyncio ClientEvent "
          f"{event_med:.3f} ms, command get->reply {get_med:.3f} ms")
    assert put_med < 5.0 and event_med < 10.0 and get_med < 20.0
