"""``python -m smartweldd.bench.flood``: the issue-12 flood, measured (docs/security.md).

A daemon-side ZenohApi (router on loopback, the default limits) is flooded with ``get_movelist`` by one client
at ``--rate`` queries per second for ``--seconds``, while a second client watches the status heartbeat. Prints
the answers by kind, the heartbeats the watcher got against the expected number, the most commands in flight,
and the process's RSS before and after (one process holds both sides, so RSS covers the daemon's part).
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import json
import resource
import socket
import time
from datetime import UTC, datetime

import zenoh

from smartweldd.adapters.zenoh_client import ZenohClient
from smartweldd.adapters.zenoh_server import ZenohApi
from smartweldd.adapters.zenoh_session import session_config
from smartweldd.api.models import Command, Reply, Status
from smartweldd.config import ZenohConfig


def _rss_mb() -> float:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


async def flood(rate: float, seconds: float) -> dict[str, object]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]

    async def handler(cmd: Command) -> Reply:
        return Reply(command=cmd.NAME)

    cfg = ZenohConfig(mode="router", listen=[f"tcp/127.0.0.1:{port}"])
    loop = asyncio.get_running_loop()
    answers: collections.Counter[str] = collections.Counter()
    async with ZenohApi(cfg, "cell1", handler) as api:
        api.publish_status(Status(cell_id="cell1", state="ready", since=datetime.now(UTC), controller_link="up"))
        async with ZenohClient([f"tcp/127.0.0.1:{port}"], cell_id="cell1") as watcher:
            await watcher.next_event(topics=["status"], timeout_s=5.0)
            rss0 = _rss_mb()
            inflight = 0
            with zenoh.open(session_config("client", connect=[f"tcp/127.0.0.1:{port}"])) as flooder:
                def on_reply(reply: zenoh.Reply) -> None:
                    if reply.ok is not None:
                        body = reply.ok.payload.to_bytes()
                    else:
                        body = reply.err.payload.to_bytes() if reply.err is not None else b""
                    try:
                        a = json.loads(body)
                        kind = "ok" if a["ok"] else a["error"]["code"]
                    except (ValueError, KeyError, TypeError):
                        kind = "zenoh-error"
                    loop.call_soon_threadsafe(answers.update, [kind])

                beats = 0
                t0 = time.monotonic()
                sent = 0
                while (now := time.monotonic()) - t0 < seconds:
                    due = int((now - t0) * rate)
                    while sent < due:
                        flooder.get("smartweld/cell1/cmd/get_movelist",
                                    zenoh.handlers.Callback(on_reply, indirect=False), payload=b"{}", timeout=10.0)
                        sent += 1
                    inflight = max(inflight, len(api.commands.tasks))
                    while not watcher.events.empty():
                        ev = watcher.events.get_nowait()
                        beats += ev.topic == "status"
                    await asyncio.sleep(0.01)
                elapsed = time.monotonic() - t0
                await asyncio.sleep(1.0)
            rss1 = _rss_mb()
    return {"sent": sent, "seconds": round(elapsed, 1), "answers": dict(answers),
            "unanswered": sent - sum(answers.values()), "heartbeats": beats,
            "heartbeats_expected": int(elapsed / cfg.status_heartbeat_s), "max_inflight": inflight,
            "rss_mb_before": round(rss0, 1), "rss_mb_after": round(rss1, 1)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0, help="queries per second (default 1000)")
    parser.add_argument("--seconds", type=float, default=10.0, help="how long (default 10)")
    args = parser.parse_args(argv)
    print(json.dumps(asyncio.run(flood(args.rate, args.seconds))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
