"""Identities and access control on loopback, through Zenoh's own mechanisms (issue 12): the daemon's
ZenohApi as a router with mutual TLS (identity = certificate common name) or user/password (identity = user
name) and ``access_control`` built from ``[zenoh.access]``; HMIs are real client sessions.

Roles here: op1 operator, viewer1 viewer, stop1 stopper, guest authenticated without a role; anonymous has no
certificate / no password, intruder a certificate of another CA or a wrong password. The handler is a
recording cell: whatever reaches it is in ``cell.received`` - a denied attempt must leave it empty.
"""

from __future__ import annotations

import asyncio
import shutil
import socket
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import pytest
import zenoh

from smartweldd.adapters.certs import Identity, make_set
from smartweldd.adapters.zenoh_client import ZenohClient
from smartweldd.adapters.zenoh_server import ZenohApi
from smartweldd.adapters.zenoh_session import ApiError, session_config
from smartweldd.api.keys import CellKeys
from smartweldd.api.models import Command, Reply, Status
from smartweldd.config import ZenohAccessConfig, ZenohAuthConfig, ZenohConfig, ZenohTlsConfig

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl makes the certificates")

OPERATE = {"execute": {"confirm": True}, "home": {}, "discard": {}, "reprocess": {"params": {}},
           "set_pattern": {"workpieces": [{"x_mm": 0, "y_mm": 0, "rz_deg": 0}]}}
READ = ("get_status", "get_movelist")
PASSWORDS = {"op1": "pw-operator-1", "viewer1": "pw-viewer-1", "stop1": "pw-stop-1", "guest": "pw-guest-1"}
KEYS = CellKeys("smartweld", "cell1")
DENIED_WAIT_S = 0.5  # a denied get ends at its timeout: nothing answers it


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    make_set(out, [Identity("smartweldd-daemon"), *(Identity(n) for n in PASSWORDS)])
    other = out / "other-ca"  # a certificate that no CA of ours signed
    make_set(other, [Identity("op1")])
    return out


@dataclass
class RecordingCell:
    """What the daemon's handler was asked; it answers every command."""

    received: list[str] = field(default_factory=list)

    async def __call__(self, cmd: Command) -> Reply:
        self.received.append(cmd.NAME)
        return Reply(command=cmd.NAME, message=f"{cmd.NAME} done by the daemon")


@dataclass
class Cell:
    api: ZenohApi
    handler: RecordingCell
    endpoint: str
    login: Callable[..., ZenohClient]
    raw: Callable[[str | None], zenoh.Config]


def _daemon_cfg(backend: str, certs: Path, port: int, tmp: Path) -> ZenohConfig:
    access = ZenohAccessConfig(enabled=True, operators=["op1"], viewers=["viewer1"], stoppers=["stop1"])
    if backend == "mtls":
        tls = ZenohTlsConfig(root_ca_certificate=str(certs / "ca.pem"),
                             certificate=str(certs / "smartweldd-daemon.pem"),
                             private_key=str(certs / "smartweldd-daemon.key"), enable_mtls=True)
        return ZenohConfig(mode="router", listen=[f"tls/127.0.0.1:{port}"], tls=tls, access=access,
                           status_heartbeat_s=0.2)
    users = tmp / "users.txt"
    users.write_text("".join(f"{u}:{p}\n" for u, p in PASSWORDS.items()), encoding="utf-8")
    return ZenohConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"],
                       auth=ZenohAuthConfig(dictionary_file=str(users)), access=access, status_heartbeat_s=0.2)


def _client_security(backend: str, certs: Path, who: str | None) -> tuple[ZenohTlsConfig | None,
                                                                          ZenohAuthConfig | None]:
    if backend == "mtls":
        if who is None:
            return ZenohTlsConfig(root_ca_certificate=str(certs / "ca.pem")), None
        base = certs / "other-ca" if who == "intruder" else certs
        name = "op1" if who == "intruder" else who
        return ZenohTlsConfig(root_ca_certificate=str(certs / "ca.pem"), certificate=str(base / f"{name}.pem"),
                              private_key=str(base / f"{name}.key"), enable_mtls=True), None
    if who is None:
        return None, None
    return None, ZenohAuthConfig(user="op1" if who == "intruder" else who,
                                 password="wrong" if who == "intruder" else PASSWORDS[who])


@pytest.fixture(params=["mtls", "usrpwd"])
async def cell(request: pytest.FixtureRequest, certs: Path, tmp_path: Path) -> AsyncIterator[Cell]:
    backend = request.param
    port = free_port()
    proto = "tls" if backend == "mtls" else "tcp"
    endpoint = f"{proto}/127.0.0.1:{port}"
    handler = RecordingCell()

    def login(who: str | None, **kw: object) -> ZenohClient:
        tls, auth = _client_security(backend, certs, who)
        return ZenohClient([endpoint], cell_id="cell1", timeout_s=DENIED_WAIT_S, tls=tls, auth=auth,
                           **kw)  # type: ignore[arg-type]

    def raw(who: str | None) -> zenoh.Config:
        tls, auth = _client_security(backend, certs, who)
        return session_config("client", connect=[endpoint], tls=tls, auth=auth)

    async with ZenohApi(_daemon_cfg(backend, certs, port, tmp_path), "cell1", handler) as api:
        api.publish_status(Status(cell_id="cell1", state="idle", since=datetime.now(UTC), controller_link="up"))
        yield Cell(api, handler, endpoint, login, raw)


async def _may_open(cell: Cell, who: str | None) -> ZenohClient | None:
    """The client opened, or None when the daemon refused the session itself (no or a bad credential)."""
    client = cell.login(who)
    try:
        await client.__aenter__()
    except ApiError:
        return None
    return client


# --------------------------------------------------------------------------------------------- denials

@pytest.mark.parametrize("who", [None, "intruder", "viewer1", "guest", "stop1"])
async def test_only_an_operator_may_change_the_cell(cell: Cell, who: str | None) -> None:
    client = await _may_open(cell, who)
    if client is None:
        # mutual TLS / user-password: the daemon does not even open a session for them
        assert who in (None, "intruder")
        assert cell.handler.received == []
        return
    try:
        for name, body in OPERATE.items():
            with pytest.raises(ApiError, match="no answer"):
                await client.command(name, body)
    finally:
        await client.__aexit__(None, None, None)
    assert cell.handler.received == []  # nothing reached the daemon: nothing changed


async def test_anonymous_and_wrong_credentials_cannot_open_a_session(cell: Cell) -> None:
    for who in (None, "intruder"):
        with pytest.raises(ApiError, match="cannot open the Zenoh session"):
            async with cell.login(who):
                pass
    assert cell.handler.received == []


async def test_an_operator_may_do_everything(cell: Cell) -> None:
    async with cell.login("op1", subscribe=True) as op:
        for name, body in OPERATE.items():
            answer = await op.command(name, body, timeout_s=5.0)
            assert answer["ok"] is True and answer["message"] == f"{name} done by the daemon"
        for name in (*READ, "abort"):
            assert (await op.command(name, timeout_s=5.0))["ok"] is True
        ev = await op.next_event(topics=["status"], timeout_s=5.0)
        assert isinstance(ev.payload, Status)
    assert cell.handler.received == [*OPERATE, *READ, "abort"]


async def test_a_viewer_may_watch_and_read(cell: Cell) -> None:
    async with cell.login("viewer1") as viewer:
        alive = await viewer.next_event(topics=["alive"], timeout_s=5.0)
        assert alive.alive is True
        ev = await viewer.next_event(topics=["status"], timeout_s=5.0)
        assert isinstance(ev.payload, Status) and ev.payload.state == "idle"
        for name in READ:
            assert (await viewer.command(name, timeout_s=5.0))["ok"] is True
    assert cell.handler.received == list(READ)


@pytest.mark.parametrize("who", ["op1", "viewer1", "stop1", "guest"])
async def test_every_authenticated_identity_may_abort(cell: Cell, who: str) -> None:
    async with cell.login(who, subscribe=False) as client:
        answer = await client.command("abort", timeout_s=5.0)
    assert answer["ok"] is True
    assert cell.handler.received == ["abort"]


async def test_a_role_without_rights_sees_nothing(cell: Cell) -> None:
    # guest and stop1 passed authentication but may not watch: no status, no token reach them
    async with cell.login("guest") as guest:
        with pytest.raises(TimeoutError):
            await guest.next_event(topics=["status", "alive"], timeout_s=0.6)  # heartbeats are 0.2 s


# ------------------------------------------------------------------------- publishing and queryables

@pytest.mark.parametrize("who", ["viewer1", "guest"])
async def test_a_viewer_cannot_publish_a_fake_status(cell: Cell, who: str) -> None:
    fake = Status(cell_id="cell1", state="fault", since=datetime.now(UTC), controller_link="down")
    async with cell.login("op1") as op, cell.login(who, subscribe=False) as attacker:
        await op.next_event(topics=["status"], timeout_s=5.0)
        for _ in range(20):
            attacker.publish(fake)
        # a round trip on the same session: the puts have reached the router (and were dropped) before it
        await attacker.command("abort", timeout_s=5.0)
        cell.api.publish_status(Status(cell_id="cell1", state="ready", since=datetime.now(UTC),
                                       controller_link="up"))
        ev = await op.wait_for(lambda e: e.topic == "status" and e.payload.state != "idle",  # type: ignore[union-attr]
                               timeout_s=5.0)
        assert ev.payload.state == "ready"  # type: ignore[union-attr]
        assert op.invalid == 0
    assert cell.api.alerts == []  # nothing foreign ever reached the daemon's session


async def test_a_viewer_cannot_answer_for_the_cell_nor_hold_its_token(cell: Cell) -> None:
    loop = asyncio.get_running_loop()
    with zenoh.open(cell.raw("viewer1")) as attacker:
        def fake_abort(query: zenoh.Query) -> None:
            query.reply(query.key_expr, b'{"ok": true, "command": "abort", "message": "attacker"}')
            query.drop()
        q = attacker.declare_queryable(KEYS.cmd("abort"), fake_abort)
        token = attacker.liveliness().declare_token(KEYS.alive)
        put = attacker.declare_publisher(KEYS.status)
        put.put(b"{}")
        with zenoh.open(cell.raw("op1")) as op:
            replies = await loop.run_in_executor(None, lambda: list(op.get(KEYS.cmd("abort"), timeout=2.0)))
            tokens = await loop.run_in_executor(None, lambda: list(op.liveliness().get(KEYS.alive, timeout=1.0)))
        bodies = [r.ok.payload.to_string() for r in replies if r.ok is not None]
        assert len(bodies) == 1 and "done by the daemon" in bodies[0]  # only the daemon answered
        assert len([t for t in tokens if t.ok is not None]) == 1  # only the daemon's token
        token.undeclare()
        q.undeclare()
    assert cell.api.alerts == []


@pytest.mark.parametrize("who,can_home", [("op1", True), ("viewer1", False)])
async def test_smartweldd_watch_logs_in(cell: Cell, certs: Path, tmp_path: Path, who: str, can_home: bool) -> None:
    """``smartweldd watch`` with the login options (line mode: one command per line on stdin)."""
    import subprocess
    import sys

    if cell.endpoint.startswith("tls/"):
        login = ["--ca", str(certs / "ca.pem"), "--cert", str(certs / f"{who}.pem"), "--key",
                 str(certs / f"{who}.key")]
    else:
        pw = tmp_path / "pw"
        pw.write_text(PASSWORDS[who] + "\n", encoding="utf-8")
        login = ["--user", who, "--password-file", str(pw)]
    argv = [sys.executable, "-m", "smartweldd", "watch", "--connect", cell.endpoint, "--cell", "cell1",
            "--timeout", "1.0", *login]
    out = await asyncio.to_thread(subprocess.run, argv, input="status\nhome\nq\n", capture_output=True,
                                  text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "[alive] cell1 up" in out.stdout and "get_status: ok" in out.stdout  # logged in, read the status
    assert ("home: ok" in out.stdout) is can_home
    assert ("home" in cell.handler.received) is can_home  # a viewer's home never reached the daemon
