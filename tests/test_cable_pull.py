"""The cable pulled between the daemon and the controller: no FIN, no RST, just silence (issue 9).

A TCP proxy on 127.0.0.1 sits between the real daemon and the simulated controller, one port per channel.
``cut()`` black-holes it: bytes are read and dropped both ways and no close is passed on, as with a pulled
cable. ``restore()`` passes traffic again: connections opened during the cut get their buffered bytes
delivered (TCP retransmits them once the cable is back), the ones from before the cut are closed (both ends
have given them up by then).

For executing, homing and recording: the controller stops the motion within peer_timeout_s + 0.5 s, the
daemon shows the fault within the same bound, its controller_link is up again within 2 s of the cable
returning, and the cell stays in fault, with the reason, until the operator acts. In recording, the samples
before the cut are in the MCAP.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
from simcell import sim_config, status_is

from smartweldd.adapters.mcap_log import read_demo
from smartweldd.adapters.zenoh_api import ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import cell_config, free_port, scenario_for
from smartweldd.config import Config
from smartweldd.daemon import Daemon
from smartweldd.sim.controller import SimController

REPO = Path(__file__).resolve().parents[1]


class CablePullProxy:
    """One forwarding port per upstream port; ``cut`` black-holes everything, ``restore`` passes it again."""

    def __init__(self, upstream_ports: tuple[int, int]) -> None:
        self.upstream = upstream_ports
        self.ports: tuple[int, int] = (0, 0)
        self._servers: list[asyncio.Server] = []
        self._passing = asyncio.Event()
        self._passing.set()
        self._conns: list[tuple[asyncio.StreamWriter, asyncio.StreamWriter | None]] = []
        self._tasks: set[asyncio.Task[None]] = set()
        self.cut_at: float | None = None

    async def __aenter__(self) -> CablePullProxy:
        for up in self.upstream:
            self._servers.append(await asyncio.start_server(
                lambda r, w, up=up: self._spawn(self._client(r, w, up)), "127.0.0.1", 0))
        self.ports = tuple(s.sockets[0].getsockname()[1] for s in self._servers)  # type: ignore[assignment]
        return self

    async def __aexit__(self, *exc: object) -> None:
        for s in self._servers:
            s.close()
        for t in list(self._tasks):
            t.cancel()
        for a, b in self._conns:
            a.transport.abort()
            if b is not None:
                b.transport.abort()

    def _spawn(self, coro) -> None:  # type: ignore[no-untyped-def]
        t = asyncio.ensure_future(coro)
        self._tasks.add(t)
        t.add_done_callback(self._tasks.discard)

    def cut(self) -> None:
        """Pull the cable: from now on nothing passes and nothing is closed."""
        self.cut_at = time.monotonic()
        self._passing.clear()

    def restore(self) -> None:
        """Plug it back in: connections from before the cut are dead (closed now), newer ones flow."""
        for a, b in self._conns:
            if b is not None and getattr(a, "_before_cut", False):
                a.transport.abort()
                b.transport.abort()
        self._passing.set()

    async def _client(self, cr: asyncio.StreamReader, cw: asyncio.StreamWriter, up: int) -> None:
        # a connection made during the cut waits (its bytes buffered by TCP) until the cable is back
        await self._passing.wait()
        try:
            ur, uw = await asyncio.open_connection("127.0.0.1", up)
        except OSError:
            cw.transport.abort()
            return
        cw._before_cut = True  # type: ignore[attr-defined]  # marked dead if a cut comes while it lives
        self._conns.append((cw, uw))
        self._spawn(self._pipe(cr, uw))
        self._spawn(self._pipe(ur, cw))

    async def _pipe(self, r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        with contextlib.suppress(OSError, asyncio.CancelledError):
            while data := await r.read(65536):
                if self._passing.is_set():
                    w.write(data)
                    await w.drain()
            # EOF: a FIN passes only while the cable is in; during the cut it is lost like everything else
            if self._passing.is_set():
                w.close()


def _cfg(tmp_path: Path, speed: float) -> Config:
    # 3 s of silence, not sim.toml's 1 s: sim, proxy and daemon share one event loop here, and on a loaded
    # machine (load 15 on 2 cores) a stall of that loop of well over a second was seen; the bounds scale with it
    return sim_config(tmp_path, speed=speed, link={"peer_timeout_s": 3.0, "heartbeat_s": 0.25})


@contextlib.asynccontextmanager
async def cell_through_proxy(cfg: Config, tmp_path: Path) -> AsyncIterator[
        tuple[SimController, CablePullProxy, Daemon, ZenohClient]]:
    async with SimController(cfg, scenario_for(cfg), ports=(0, 0), autostart_scenario=False) as sim, \
            CablePullProxy(sim.ports) as proxy:
        dcfg = cell_config(cfg, sim, free_port(), str(tmp_path))
        dcfg = dcfg.model_copy(update={"link": dcfg.link.model_copy(update={
            "command_port": proxy.ports[0], "stream_port": proxy.ports[1]})})
        daemon = Daemon(dcfg)
        stop = asyncio.Event()
        task = asyncio.create_task(daemon.run(stop.wait), name="daemon")
        try:
            await asyncio.wait_for(daemon.started(), 15.0)
            async with ZenohClient([dcfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=15.0) as hmi:
                yield sim, proxy, daemon, hmi
        finally:
            stop.set()
            async with asyncio.timeout(dcfg.daemon.shutdown_timeout_s + 5):
                await task


async def _motion_stopped(sim: SimController, timeout_s: float) -> float:
    """When the controller stopped the motion for the lost link (monotonic time)."""
    await sim.wait_until(lambda: sim.log.link_stops > 0, timeout_s)
    return time.monotonic()


async def _pull_and_replug(sim: SimController, proxy: CablePullProxy, daemon: Daemon, hmi: ZenohClient,
                           *, in_motion: bool) -> None:
    timeout_s = daemon.cfg.link.peer_timeout_s
    bound = timeout_s + 0.5
    proxy.cut()
    assert proxy.cut_at is not None
    if in_motion:
        stopped = await _motion_stopped(sim, 3 * bound)
        assert stopped - proxy.cut_at <= bound, f"motion stopped {stopped - proxy.cut_at:.2f} s after the cut"
        assert not sim.executing
    ev = await hmi.wait_for(status_is("fault"), timeout_s=3 * bound)
    assert time.monotonic() - proxy.cut_at <= bound + 0.3  # + the Zenoh hop to this HMI
    assert isinstance(ev.payload, Status) and ev.payload.last_error is not None
    reason = ev.payload.last_error.reason
    assert "lost" in reason or "no ACK" in reason, reason  # the link, whichever wait noticed it first
    await asyncio.sleep(0.5)  # simulated time passing: the cable stays out a little longer
    proxy.restore()
    t_back = time.monotonic()
    ev = await hmi.wait_for(status_is("fault", "up"), timeout_s=5.0)
    assert time.monotonic() - t_back <= 2.0, f"link up {time.monotonic() - t_back:.2f} s after the replug"
    await asyncio.sleep(0.5)  # simulated time passing: nobody acts
    st = daemon.status()
    assert st.state == "fault" and st.controller_link == "up" and st.last_error is not None
    assert st.last_error.reason == reason and not sim.executing


@pytest.mark.parametrize("phase", ["executing", "homing"])
async def test_cable_pulled_in_motion(tmp_path: Path, phase: str) -> None:
    """The motion stops within peer_timeout_s + 0.5 s with no FIN and no RST (v1: it ran on), the daemon
    faults within the same bound, reconnects within 2 s of the replug and stays in fault."""
    speed = 3.0 if phase == "executing" else 1.5  # homing lasts a few seconds of wall time
    async with cell_through_proxy(_cfg(tmp_path, speed=speed), tmp_path) as (sim, proxy, daemon, hmi):
        await hmi.wait_for(status_is("idle", "up"))
        sim.start_scenario()
        if phase == "executing":
            await hmi.wait_for(lambda e: e.topic == "progress", timeout_s=60.0)
        else:
            await hmi.wait_for(status_is("homing"), timeout_s=60.0)
        async with asyncio.timeout(3.0):
            await sim.wait_until(lambda: sim.executing, 3.0)  # HOME follows the daemon's state change
            # homing takes a second or two of this sim: slow its clock so the cut (3 s to notice) comes mid-move
            sim.speed_factor = 0.1
            await asyncio.sleep(0.2)  # simulated time passing: HOME's ACK is through before the cable goes
        await _pull_and_replug(sim, proxy, daemon, hmi, in_motion=True)


async def test_cable_pulled_while_recording_keeps_the_samples(tmp_path: Path) -> None:
    """Recording: the daemon faults within the bound, and the MCAP keeps the samples from before the cut."""
    async with cell_through_proxy(_cfg(tmp_path, speed=2.0), tmp_path) as (sim, proxy, daemon, hmi):
        await hmi.wait_for(status_is("idle", "up"))
        sim.start_scenario()
        await hmi.wait_for(status_is("recording"), timeout_s=30.0)
        await asyncio.sleep(1.0)  # simulated time passing: some demonstration is recorded
        n_before = daemon.metrics.samples_recorded
        assert n_before > 20
        await _pull_and_replug(sim, proxy, daemon, hmi, in_motion=False)
        files = await daemon.demos_written(1, timeout_s=10.0)
        log = await asyncio.to_thread(read_demo, files[0])
        assert len(log.t_s) >= n_before
