"""The daemon on a bad day: the controller lost while recording and while executing, bouncing buttons, and
SIGTERM to a real ``smartweldd run`` process (with sd_notify checked against a fake NOTIFY_SOCKET)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import sys
from pathlib import Path

import pytest
from simcell import sim_config, status_is

from smartweldd.adapters.mcap_log import read_demo
from smartweldd.adapters.zenoh_api import ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import cell_config, free_port, sim_cell
from smartweldd.daemon import Daemon
from smartweldd.errors import LinkError
from smartweldd.sim.controller import SimController
from smartweldd.sim.faults import Faults

REPO = Path(__file__).resolve().parents[1]
SIM_TOML = REPO / "config" / "sim.toml"


async def test_controller_lost_while_recording(tmp_path: Path) -> None:
    cfg = sim_config(tmp_path, speed=4.0)  # 9.7 s of demonstration take 2.4 s: time to pull the cable
    async with sim_cell(cfg, data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("idle", "up"))
        sim.start_scenario()
        await hmi.wait_for(status_is("recording"))
        await asyncio.sleep(0.4)  # simulated time passing: 0.4 s of demonstration before the cable is pulled
        sim.drop_connections()
        ev = await hmi.wait_for(status_is("fault"))
        assert isinstance(ev.payload, Status) and ev.payload.last_error is not None
        assert "controller link lost" in ev.payload.last_error.reason
        assert ev.payload.controller_link == "down"
        await hmi.wait_for(status_is("fault", "up"), timeout_s=10.0)  # it reconnected by itself
        # the partial demonstration was finished into a readable file
        (path,) = await daemon.demos_written(1)
        log = await asyncio.to_thread(read_demo, path)
        assert path.suffix == ".mcap" and 10 < len(log.t_s) < 2.4 * 250
        assert [(t.from_state, t.to_state) for t in log.transitions][-1] == ("recording", "fault")
        assert "lost" in (log.transitions[-1].reason or "")
        assert log.movelist is None
        # the operator clears the fault from the HMI: home, then idle
        r = await hmi.command("home")
        assert r["ok"], r
        await hmi.wait_for(status_is("idle"), timeout_s=10.0)
    assert daemon.metrics.samples_recorded == len(log.t_s)


async def test_controller_lost_while_executing(tmp_path: Path) -> None:
    cfg = sim_config(tmp_path, speed=5.0)
    async with sim_cell(cfg, data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("idle", "up"))
        sim.start_scenario()
        await hmi.wait_for(lambda e: e.topic == "progress", timeout_s=15.0)
        assert sim.executing
        sim.drop_connections()
        ev = await hmi.wait_for(status_is("fault"))
        assert isinstance(ev.payload, Status) and ev.payload.last_error is not None
        assert "lost" in ev.payload.last_error.reason and ev.payload.has_movelist
        await hmi.wait_for(status_is("fault", "up"), timeout_s=10.0)
        # on reconnecting from fault the daemon aborts first: the list must not run on unobserved
        await sim.wait_until(lambda: not sim.executing, timeout_s=5.0)
        r = await hmi.command("execute", {"confirm": True})
        assert r["ok"] is False and r["error"]["code"] == "rejected" and r["error"]["state"] == "fault"
        r = await hmi.command("home")
        assert r["ok"], r
        ev = await hmi.wait_for(status_is("ready"), timeout_s=10.0)  # the move list is kept for a new run
        await asyncio.sleep(0.3)  # time passes: an unconfirmed re-run would have left ready by now
        assert daemon.machine.state.value == "ready"  # and is not re-run without a new confirmation
    files = await daemon.demos_written(1)
    log = await asyncio.to_thread(read_demo, files[0])
    assert log.movelist is not None and not log.partial


async def test_duplicate_button_edges_are_ignored(tmp_path: Path) -> None:
    cfg = sim_config(tmp_path)
    faults = Faults(duplicate_buttons=True)
    async with sim_cell(cfg, data_dir=str(tmp_path), faults=faults) as (_sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("executing"), timeout_s=15.0)
    assert daemon.metrics.rejected_events == 0  # a doubled Down would have stopped the recording at once


async def test_infeasible_program_faults_with_the_reason(tmp_path: Path) -> None:
    cfg = sim_config(tmp_path)
    async with sim_cell(cfg, data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("idle", "up"))
        # a second workpiece 800 mm further out: beyond the workspace (x <= 950 mm) whatever the planner does
        far = {"workpieces": [{"x_mm": 0, "y_mm": 0, "rz_deg": 0}, {"x_mm": 800, "y_mm": 0, "rz_deg": 0}]}
        r = await hmi.command("set_pattern", far)
        assert r["ok"] and "2 workpiece" in r["message"]
        sim.start_scenario()
        # the scenario (~8 s) and planning two workpieces; a bound, not a timing: a loaded machine needs more
        ev = await hmi.wait_for(status_is("fault"), timeout_s=60.0)
        assert isinstance(ev.payload, Status) and ev.payload.last_error is not None
        assert ev.payload.last_error.code == "infeasible" and "workpiece 2" in ev.payload.last_error.reason
        assert not ev.payload.has_movelist
        r = await hmi.command("get_movelist")
        assert r["ok"] and r["movelist"] is None  # nothing infeasible is ever offered for execution
        r = await hmi.command("discard")
        assert r["ok"], r
        await hmi.wait_for(status_is("idle"))
    (path,) = await daemon.demos_written(1)
    log = await asyncio.to_thread(read_demo, path)
    assert log.movelist is None and log.processing is not None and log.processing["ok"] is False
    assert log.pattern is not None and len(log.pattern["workpieces"]) == 2
    assert log.diagnostics is not None and log.diagnostics["problems"]


async def test_a_controller_of_another_protocol_version_ends_the_daemon(tmp_path: Path) -> None:
    cfg = sim_config(tmp_path)
    async with SimController(cfg, None, ports=(0, 0), faults=Faults(hello_version=99)) as sim:
        daemon = Daemon(cell_config(cfg, sim, free_port(), str(tmp_path)))
        with pytest.raises(LinkError, match="refused") as ei:
            await asyncio.wait_for(daemon.run(), 10.0)  # no shutdown trigger: it must end by itself
    assert ei.value.exit_code == 4 and not isinstance(ei.value, BaseExceptionGroup)


# ------------------------------------------------------------------------------------ SIGTERM + sd_notify
async def _notify_messages(sock: socket.socket, out: list[str], seen: asyncio.Event) -> None:
    loop = asyncio.get_running_loop()
    while True:
        data = await loop.sock_recv(sock, 4096)
        out.extend(data.decode().split("\n"))
        seen.set()


async def _wait_message(out: list[str], seen: asyncio.Event, pred, timeout_s: float) -> str:  # type: ignore[no-untyped-def]
    async with asyncio.timeout(timeout_s):
        while True:
            for msg in out:
                if pred(msg):
                    return msg
            seen.clear()
            await seen.wait()


async def test_sigterm_stops_a_real_daemon_cleanly(tmp_path: Path) -> None:
    cfg = sim_config(tmp_path, speed=4.0)
    notify_path = str(tmp_path / "notify.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(notify_path)
    rx.setblocking(False)
    from smartweldd.commands.demo_cycle import scenario_for

    async with SimController(cfg, scenario_for(cfg), ports=(0, 0)) as sim:
        cmd, st = sim.ports
        env = {**os.environ, "NOTIFY_SOCKET": notify_path, "WATCHDOG_USEC": "400000",
               "SMARTWELDD__LINK__COMMAND_PORT": str(cmd), "SMARTWELDD__LINK__STREAM_PORT": str(st),
               "SMARTWELDD__DAEMON__DATA_DIR": f'"{tmp_path}"', "SMARTWELDD__DAEMON__WRITE_PLOTS": "false",
               "SMARTWELDD__ZENOH__LISTEN": f'["tcp/127.0.0.1:{free_port()}"]', "JOURNAL_STREAM": "8:1"}
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "smartweldd", "run", "--config", str(SIM_TOML), cwd=REPO, env=env,
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        messages: list[str] = []
        seen = asyncio.Event()
        reader = asyncio.create_task(_notify_messages(rx, messages, seen))
        try:
            await _wait_message(messages, seen, lambda m: m == "READY=1", 20.0)
            await _wait_message(messages, seen, lambda m: m == "STATUS=recording", 10.0)
            await asyncio.sleep(0.3)  # simulated time passing: some demonstration is recorded before the stop
            proc.send_signal(signal.SIGTERM)
            async with asyncio.timeout(cfg.daemon.shutdown_timeout_s + 3):
                _, stderr = await proc.communicate()
            # the daemon's last datagram; once it is read, every earlier one is too
            await _wait_message(messages, seen, lambda m: m == "STATUS=stopped", 2.0)
        finally:
            reader.cancel()
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
            rx.close()
    assert proc.returncode == 0, stderr.decode()[-2000:]
    assert "STOPPING=1" in messages and messages.index("STOPPING=1") > messages.index("READY=1")
    assert messages.count("WATCHDOG=1") >= 2
    assert {"STATUS=idle", "STATUS=lead_through", "STATUS=recording"} <= set(messages)
    # the log went out as JSON lines (journald), each with the state and the demo id
    lines = [json.loads(x) for x in stderr.decode().splitlines() if x.startswith("{")]
    assert lines and all("state" in x and "demo_id" in x for x in lines)
    assert any(x["event"] == "daemon_stopping" and x["state"] == "recording" for x in lines)
    # the demonstration cut short by the stop is a finished, readable file
    await asyncio.to_thread(_check_stopped_demo, tmp_path)


def _check_stopped_demo(tmp_path: Path) -> None:
    assert not list(tmp_path.glob("*.part"))
    (path,) = tmp_path.glob("*.mcap")
    log = read_demo(path)
    assert not log.partial and len(log.t_s) > 10 and log.movelist is None
