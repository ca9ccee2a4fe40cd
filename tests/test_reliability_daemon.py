"""The daemon's ways out (issue 15), over real TCP to the simulated controller and real Zenoh: a processing
job past ``daemon.processing_timeout_s`` or aborted by the operator ends in fault with the reason; SIGTERM
during processing stops the job and the process exits; a SIGKILLed daemon leaves no pipeline child behind."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import sys
from pathlib import Path

from procs import children as _children
from procs import gone as _gone
from simcell import sim_config, status_is

from smartweldd.adapters.zenoh_api import ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import free_port, sim_cell
from smartweldd.config import Config

REPO = Path(__file__).resolve().parents[1]
SIM_TOML = REPO / "config" / "sim.toml"


def _cfg(tmp_path: Path, **daemon: object) -> Config:
    return sim_config(tmp_path, auto_confirm=False, **daemon)


async def test_processing_past_its_timeout_faults_naming_the_key(tmp_path: Path) -> None:
    # 1 ms: every real job is longer, so the worker is always killed; the bound is the config's
    cfg = _cfg(tmp_path, processing_timeout_s=0.001)
    async with sim_cell(cfg, data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("idle", "up"))
        pid = daemon.runner.worker.child_pid
        sim.start_scenario()
        ev = await hmi.wait_for(status_is("fault"), timeout_s=20.0)
        assert isinstance(ev.payload, Status) and ev.payload.last_error is not None
        reason = ev.payload.last_error.reason
        assert "daemon.processing_timeout_s" in reason and "killed" in reason, reason
        assert not ev.payload.has_movelist
        r = await hmi.command("discard")  # the way out: back to idle for a new demonstration
        assert r["ok"], r
        await hmi.wait_for(status_is("idle"))
        assert daemon.runner.worker.child_pid not in (None, pid)  # a fresh, warm child for the next one


async def test_abort_stops_processing_and_faults_with_the_reason(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path)
    async with sim_cell(cfg, data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("idle", "up"))
        # 60 copies of the workpiece: processing takes seconds, time for the operator's abort
        many = {"workpieces": [{"x_mm": 0, "y_mm": 0, "rz_deg": 0}] * 60}
        r = await hmi.command("set_pattern", many)
        assert r["ok"], r
        sim.start_scenario()
        await hmi.wait_for(status_is("processing"), timeout_s=20.0)
        # the abort must land while the finish runs in the child: on entering processing the last batch of
        # the recording may still be on its way, and between two jobs the child is idle and rightly kept
        await asyncio.wait_for(daemon.runner.worker.wait_for_job("session_finish"), 20.0)
        pid = daemon.runner.worker.child_pid
        r = await hmi.command("abort")
        assert r["ok"], r
        ev = await hmi.wait_for(status_is("fault"), timeout_s=10.0)
        assert isinstance(ev.payload, Status) and ev.payload.last_error is not None
        assert "aborted by the operator" in ev.payload.last_error.reason
        assert pid is not None and _gone(pid)  # the job did not run on
        r = await hmi.command("discard")
        assert r["ok"], r
        await hmi.wait_for(status_is("idle"))


async def test_a_sigkilled_daemon_leaves_no_pipeline_child(tmp_path: Path) -> None:
    # no controller at all: the worker starts before the link, which keeps retrying
    env = {**os.environ, "SMARTWELDD__LINK__COMMAND_PORT": str(free_port()),
           "SMARTWELDD__LINK__STREAM_PORT": str(free_port()),
           "SMARTWELDD__DAEMON__DATA_DIR": f'"{tmp_path}"',
           "SMARTWELDD__ZENOH__LISTEN": f'["tcp/127.0.0.1:{free_port()}"]'}
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "smartweldd", "run", "--config", str(SIM_TOML), cwd=REPO, env=env,
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
    try:
        async with asyncio.timeout(30):
            while not (kids := _children(proc.pid)):  # noqa: ASYNC110 - /proc offers nothing to await
                await asyncio.sleep(0.05)  # poll: /proc offers nothing to await
        proc.kill()
        await proc.wait()
        async with asyncio.timeout(10):
            while not all(_gone(k) for k in kids):  # noqa: ASYNC110
                await asyncio.sleep(0.05)  # poll: /proc offers nothing to await
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    assert all(_gone(k) for k in kids)


async def _notify_messages(sock: socket.socket, out: list[str], seen: asyncio.Event) -> None:
    loop = asyncio.get_running_loop()
    while True:
        data = await loop.sock_recv(sock, 4096)
        out.extend(data.decode().split("\n"))
        seen.set()


async def test_sigterm_while_processing_stops_the_job_and_the_process_exits(tmp_path: Path) -> None:
    """Issue 15: the job ran on for >= 90 s and the process outlived 'daemon_stopped' by > 20 s."""
    from smartweldd.commands.demo_cycle import scenario_for
    from smartweldd.sim.controller import SimController

    cfg = _cfg(tmp_path)
    # 200 distinct workpieces: processing takes seconds even on a quiet machine, so SIGTERM lands inside it (60
    # finished first there). Each copy is shifted a little (0.1 mm, 0.2 deg apart): identical copies would share
    # the feasibility walk cache and finish at once.
    pattern = tmp_path / "many.json"
    pattern.write_text(json.dumps({"workpieces": [
        {"x_mm": 0.1 * i, "y_mm": -0.1 * i, "rz_deg": 0.2 * i} for i in range(200)]}))
    notify_path = str(tmp_path / "notify.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(notify_path)
    rx.setblocking(False)
    async with SimController(cfg, scenario_for(cfg), ports=(0, 0)) as sim:
        cmd, st = sim.ports
        env = {**os.environ, "NOTIFY_SOCKET": notify_path,
               "SMARTWELDD__LINK__COMMAND_PORT": str(cmd), "SMARTWELDD__LINK__STREAM_PORT": str(st),
               "SMARTWELDD__DAEMON__DATA_DIR": f'"{tmp_path}"', "SMARTWELDD__DAEMON__WRITE_PLOTS": "false",
               "SMARTWELDD__DAEMON__PATTERN_FILE": f'"{pattern}"',
               "SMARTWELDD__ZENOH__LISTEN": f'["tcp/127.0.0.1:{free_port()}"]'}
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "smartweldd", "run", "--config", str(SIM_TOML), cwd=REPO, env=env,
            stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE)
        messages: list[str] = []
        seen = asyncio.Event()
        reader = asyncio.create_task(_notify_messages(rx, messages, seen))
        try:
            async with asyncio.timeout(60):
                while "STATUS=processing" not in messages:
                    seen.clear()
                    await seen.wait()
            kids = _children(proc.pid)
            assert kids  # the pipeline worker
            proc.send_signal(signal.SIGTERM)
            async with asyncio.timeout(cfg.daemon.shutdown_timeout_s + 5):
                _, stderr = await proc.communicate()
        finally:
            reader.cancel()
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
            rx.close()
    assert proc.returncode == 0, stderr.decode()[-2000:]
    assert "STATUS=ready" not in messages  # the job did not run to its end
    # the worker (and multiprocessing's resource tracker) end with the daemon; bounded, not timed
    async with asyncio.timeout(10):
        while not all(_gone(k) for k in kids):  # noqa: ASYNC110 - /proc offers nothing to await
            await asyncio.sleep(0.05)  # poll: /proc offers nothing to await
