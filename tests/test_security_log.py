"""Every denied attempt is logged by the daemon (issue 12): Zenoh drops it before our code sees it and says
so only in its own trace log, which the daemon process captures (smartweldd/adapters/zenoh_log.py)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

from smartweldd.adapters.zenoh_log import DenialLog, parse_line


def test_denials_are_parsed_counted_and_bounded() -> None:
    got: list[dict[str, object]] = []
    d = DenialLog(every=10, emit=lambda **kw: got.append(kw))
    deny = ("2026-12-18T05:00:00.1Z TRACE zenoh::net::routing::interceptor::access_control: "
            "\x1b[2m7ded93b1\x1b[0m on usrpwd(viewer1) is unauthorized to Query (ingress) on "
            "smartweld/cell1/cmd/execute")
    allow = ("2026-12-18T05:00:00.1Z TRACE zenoh::net::routing::interceptor::access_control: "
             "7ded93b1 on usrpwd(viewer1) is authorized to Put (egress) on smartweld/cell1/status")
    assert parse_line(allow) is None
    assert parse_line(deny) == {"zid": "7ded93b1", "subject": "usrpwd(viewer1)", "action": "Query (ingress)",
                                "key": "smartweld/cell1/cmd/execute"}
    for _ in range(25):
        assert d.feed(deny)
    assert not d.feed(allow)
    assert [g["times"] for g in got] == [1, 10, 20]  # a flood logs a line per 10, not per message


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_the_daemon_process_logs_what_access_control_denied(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("op1:pw-op\nviewer1:pw-view\n", encoding="utf-8")
    port = free_port()
    script = textwrap.dedent(f"""
        import asyncio, sys, zenoh
        from datetime import UTC, datetime
        from smartweldd.adapters.logging import configure_logging
        from smartweldd.adapters.zenoh_log import start_denial_log
        from smartweldd.adapters.zenoh_server import ZenohApi
        from smartweldd.adapters.zenoh_session import session_config
        from smartweldd.api.models import Reply
        from smartweldd.config import ZenohAccessConfig, ZenohAuthConfig, ZenohConfig
        configure_logging("json")
        start_denial_log()
        received = []
        async def handler(cmd):
            received.append(cmd.NAME)
            return Reply(command=cmd.NAME)
        async def main():
            cfg = ZenohConfig(mode="router", listen=["tcp/127.0.0.1:{port}"],
                              auth=ZenohAuthConfig(dictionary_file={str(users)!r}),
                              access=ZenohAccessConfig(enabled=True, operators=["op1"], viewers=["viewer1"]))
            async with ZenohApi(cfg, "cell1", handler):
                conf = session_config("client", connect=["tcp/127.0.0.1:{port}"],
                                      auth=ZenohAuthConfig(user="viewer1", password="pw-view"))
                def attack():
                    with zenoh.open(conf) as s:
                        list(s.get("smartweld/cell1/cmd/execute", payload=b'{{"confirm": true}}', timeout=0.5))
                        s.put("smartweld/cell1/status", b"{{}}")
                        s.declare_queryable("smartweld/cell1/cmd/abort", lambda q: None)
                        list(s.get("smartweld/cell1/cmd/get_status", timeout=2.0))  # allowed: a round trip
                await asyncio.to_thread(attack)
                await asyncio.sleep(0.5)  # Zenoh's trace log has no event: time for its last denial lines
            print("RECEIVED", received, file=sys.stderr, flush=True)
        asyncio.run(main())
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    events = [json.loads(line) for line in out.stderr.splitlines() if line.startswith("{")]
    denied = {(e["action"].split(" ")[0], e["key"]) for e in events if e["event"] == "zenoh_access_denied"}
    assert ("Query", "smartweld/cell1/cmd/execute") in denied, out.stderr[-2000:]
    assert ("Put", "smartweld/cell1/status") in denied
    assert any(a.startswith("Declare") and k == "smartweld/cell1/cmd/abort" for a, k in denied)
    assert "RECEIVED ['get_status']" in out.stderr  # the denied attempts changed nothing
    assert "is authorized" not in out.stdout + out.stderr  # allowed traffic is not logged
