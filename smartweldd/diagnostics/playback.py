"""Play a recorded demonstration back over Zenoh exactly as the live daemon showed it (``replay --publish``).

What an HMI sees is what it saw live, through the same :class:`~smartweldd.adapters.zenoh_api.ZenohApi`: a
status on every recorded state transition (plus the API's heartbeat), the TCP path while recording
(decimated by the API to ``zenoh.path_decimation_hz``), and the recorded move list when the cell went to
``ready``. Time runs on the demonstration's clock, ``rate`` times faster than real time. Nothing can move:
``get_status`` and ``get_movelist`` are answered, every other command is refused with the reason.

When the file holds no transitions (an old or a partial file) the live sequence is synthesised from the
samples: lead_through, recording from the first sample, processing after the last, ready with the move list.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import structlog

from smartweldd.adapters.mcap import DemoLog
from smartweldd.adapters.zenoh_api import ZenohApi
from smartweldd.api.models import (
    ErrorInfo,
    ErrorReply,
    GetMovelistRequest,
    GetStatusRequest,
    MoveListMsg,
    Reply,
    Status,
    utc_now,
)
from smartweldd.config import Config, ZenohConfig
from smartweldd.daemon.recorder import PathDecimator
from smartweldd.kinematics import fk_pose

log = structlog.get_logger("smartweldd.replay")

#: how often (wall clock) the playback loop wakes to publish what became due
_TICK_S = 0.02


@dataclass(frozen=True)
class StateStep:
    """One status change of the playback: at ``t_s`` (demonstration clock) the cell enters ``state``."""

    t_s: float
    state: str
    reason: str | None = None


def state_steps(demo: DemoLog) -> list[StateStep]:
    """The recorded transitions in time order, or a synthesised live sequence when none were recorded."""
    if demo.transitions:
        ordered = sorted(demo.transitions, key=lambda t: t.t_s)
        to_sample_clock = _event_clock(demo)
        steps = [StateStep(to_sample_clock(t.t_s), t.to_state, t.reason) for t in ordered]
        t_start = min(steps[0].t_s, float(demo.t_s[0]) if len(demo.t_s) else steps[0].t_s)
        return [StateStep(t_start, ordered[0].from_state), *steps]
    t0 = float(demo.t_s[0]) if len(demo.t_s) else 0.0
    t1 = float(demo.t_s[-1]) if len(demo.t_s) else 0.0
    steps = [StateStep(t0, "lead_through"), StateStep(t0, "recording"), StateStep(t1, "processing")]
    if demo.movelist is not None:
        dur = (demo.processing or {}).get("duration_s")
        steps.append(StateStep(t1 + (float(dur) if isinstance(dur, int | float) else 0.0), "ready"))
    return steps


def _event_clock(demo: DemoLog) -> Callable[[float], float]:
    """Map event times onto the samples' clock.

    Samples carry the controller's clock. Events the daemon stamps itself carry the host's clock. The two
    agree on a real cell, but not against a simulated controller running N times faster. The recording
    start (-> recording) and stop (recording ->) are pinned to the first and last sample. Between them
    the time is scaled, outside them it is shifted, so the processing time stays what it was.
    """
    start = next((t.t_s for t in demo.transitions if t.to_state == "recording"), None)
    stop = next((t.t_s for t in demo.transitions
                 if t.from_state == "recording" and t.to_state != "recording"), None)
    if start is None or stop is None or len(demo.t_s) < 2 or stop <= start:
        return lambda t: t
    s0, s1 = float(demo.t_s[0]), float(demo.t_s[-1])
    scale = (s1 - s0) / (stop - start)
    if abs(scale - 1.0) < 0.02:
        return lambda t: t  # one clock (a real cell): leave the recorded times alone

    def mapped(t: float) -> float:
        if t <= start:
            return s0 + (t - start)
        if t >= stop:
            return s1 + (t - stop)
        return s0 + (t - start) * scale

    return mapped


def playback_zenoh_config(base: ZenohConfig, listen: Sequence[str], connect: Sequence[str]) -> ZenohConfig:
    """The session of the playback: ``--listen`` makes it a router there, ``--connect`` alone a peer that
    listens nowhere; neither keeps the config's own zenoh section."""
    if listen:
        return base.model_copy(update={"mode": "router", "listen": list(listen), "connect": list(connect)})
    if connect:
        return base.model_copy(update={"mode": "peer", "listen": [], "connect": list(connect)})
    return base


class _Player:
    def __init__(self, demo: DemoLog, cell_id: str) -> None:
        self.demo = demo
        self.cell_id = cell_id
        self.status: Status | None = None
        self.movelist_msg: MoveListMsg | None = None
        self.published_movelist = False

    def make_status(self, state: str, reason: str | None) -> Status:
        err = ErrorInfo(code="failed", reason=reason) if state == "fault" and reason else None
        if err is None and self.status is not None:
            err = self.status.last_error
        # a state name read from the recording: pydantic checks it against CellState at run time
        return Status(cell_id=self.cell_id, state=state, since=utc_now(), age_s=0.0,  # type: ignore[arg-type]
                      demo_id=self.demo.demo_id, controller_link="up", last_error=err,
                      has_movelist=self.published_movelist)

    async def handle(self, cmd: Any) -> Reply | ErrorReply:
        name = type(cmd).NAME
        if isinstance(cmd, GetStatusRequest):
            return Reply(command=name, message="replayed status", status=self.status)
        if isinstance(cmd, GetMovelistRequest):
            ml = self.movelist_msg if self.published_movelist else None
            return Reply(command=name, message="replayed move list" if ml else "no move list yet",
                         status=self.status, movelist=ml)
        state = self.status.state if self.status is not None else "idle"
        return ErrorReply(command=name, error=ErrorInfo(
            code="rejected", state=state,
            reason=f"{name!r} rejected: this cell is a replay of {self.demo.path.name}, nothing can move"))


def _tcp_mm(demo: DemoLog, cfg: Config) -> np.ndarray:
    if len(demo.tcp_mm) == len(demo.t_s):
        return demo.tcp_mm
    pos, _ = fk_pose(demo.q_deg, cfg.robot.model())
    return pos


async def play_async(demo: DemoLog, cfg: Config, *, rate: float = 1.0, listen: Sequence[str] = (),
                     connect: Sequence[str] = (), cell_id: str | None = None, hold_s: float = 1.0,
                     wait_hmi_s: float = 5.0) -> int:
    """Publish the demonstration; returns the number of status messages published (heartbeats excluded).

    Playback starts once something subscribes to the status (at most ``wait_hmi_s`` later): Zenoh drops
    puts made before the routes to a subscriber exist, and an HMI must see the first states too.
    """
    cell = cell_id or str(demo.meta.get("cell_id") or cfg.daemon.cell_id)
    zcfg = playback_zenoh_config(cfg.zenoh, listen, connect)
    player = _Player(demo, cell)
    if demo.movelist is not None:
        player.movelist_msg = MoveListMsg.from_movelist(demo.movelist, demo.demo_id)
    steps = state_steps(demo)
    t_s = np.asarray(demo.t_s, dtype=float)
    tcp = _tcp_mm(demo, cfg)
    t_begin = min([s.t_s for s in steps] + ([float(t_s[0])] if len(t_s) else []))
    published = 0
    decimator = PathDecimator(cfg.zenoh.path_decimation_hz)
    async with ZenohApi(zcfg, cell, player.handle) as api:
        if wait_hmi_s > 0:
            seen = await api.wait_for_subscriber("status", wait_hmi_s)
            if seen:
                await asyncio.sleep(0.05)  # the match is known here; let the route settle on the far side too
            log.info("replay_hmi", subscribed=seen, waited_max_s=wait_hmi_s)
        log.info("replay_publish", demo=demo.demo_id, cell_id=cell, rate=rate, samples=len(t_s),
                 steps=len(steps))
        wall0 = time.monotonic()
        i_sample = 0
        i_step = 0
        while i_step < len(steps) or i_sample < len(t_s):
            now = t_begin + (time.monotonic() - wall0) * rate
            # publish in demonstration order: samples up to the next due state change, then that change
            while True:
                next_step = steps[i_step].t_s if i_step < len(steps) else np.inf
                horizon = min(now, next_step)
                j = int(np.searchsorted(t_s, horizon, side="right"))
                if j > i_sample:
                    # decimated as live, by the recorder's decimator (the API publishes what it is given)
                    keep = [i for i in range(i_sample, j) if decimator.keep(float(t_s[i]))]
                    if keep:
                        api.publish_path(t_s[keep].tolist(), tcp[keep].tolist(), demo_id=demo.demo_id)
                    i_sample = j
                if next_step > now:
                    break
                step = steps[i_step]
                i_step += 1
                first_ready = step.state == "ready" and not player.published_movelist
                if first_ready and player.movelist_msg is not None:
                    # as live: the move list goes out, then the status that says it exists
                    api.publish_movelist(player.movelist_msg)
                    player.published_movelist = True
                player.status = player.make_status(step.state, step.reason)
                api.publish_status(player.status)
                published += 1
            await asyncio.sleep(_TICK_S)
        if player.movelist_msg is not None and not player.published_movelist:
            api.publish_movelist(player.movelist_msg)  # a file whose transitions stop before 'ready'
            player.published_movelist = True
        await asyncio.sleep(max(0.0, hold_s))
    return published


def play(demo: DemoLog, cfg: Config, **kwargs: Any) -> int:
    """Blocking wrapper of :func:`play_async` for the CLI (its own event loop)."""
    return asyncio.run(play_async(demo, cfg, **kwargs))
