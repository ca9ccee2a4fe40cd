"""The daemon's parts on their own: the recorder writes a real MCAP file and reads it back, the decimator keeps
its rate, the signals are awaited instead of polled. The whole daemon is in test_daemon_e2e/test_daemon_faults."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from smartweldd.adapters.logging import CellLogContext
from smartweldd.adapters.mcap_log import read_demo
from smartweldd.config import Config
from smartweldd.daemon.demo import DemoState
from smartweldd.daemon.metrics import Metrics
from smartweldd.daemon.recorder import PathDecimator, Recorder
from smartweldd.daemon.samples import SampleBuffer
from smartweldd.daemon.tasks import BackgroundTasks, Signal
from smartweldd.protocol.messages import Joints


def _recorder(tmp_path: Path) -> tuple[Recorder, DemoState, Metrics]:
    cfg = Config().model_copy(update={"daemon": Config().daemon.model_copy(update={"data_dir": str(tmp_path),
                                                                                   "cell_id": "cellA"})})
    demo, metrics = DemoState(), Metrics()
    rec = Recorder(cfg, demo, metrics, BackgroundTasks(1.0), model=cfg.robot.model(),
                   log_ctx=CellLogContext(cell_id="cellA"))
    return rec, demo, metrics


def _sample(n: int, t_ms: int) -> Joints:
    return Joints(sample=n, t_ms=t_ms, joints_deg=(0.0, 10.0 + n * 0.01, 20.0, 0.0, 45.0, 90.0))


async def test_recorder_keeps_a_strictly_increasing_recording_across_the_clock_wrap(tmp_path: Path) -> None:
    rec, demo, metrics = _recorder(tmp_path)
    rec.on_joints(_sample(0, 5))  # before the recording: only the clock is noted
    rec.start()
    assert demo.demo_id is not None and demo.demo_id.endswith("-cellA") and rec.writer is not None
    t0 = (1 << 32) - 8  # the controller's ms clock wraps 8 ms into the demonstration
    for n in range(5):
        rec.on_joints(_sample(n, (t0 + 4 * n) % (1 << 32)))
    rec.on_joints(_sample(5, (t0 + 4) % (1 << 32)))  # reordered: dropped
    rec.stop()
    assert demo.t_s is not None and demo.q_deg is not None
    assert demo.t_s.tolist() == pytest.approx([0.0, 0.004, 0.008, 0.012, 0.016])
    assert demo.q_deg.shape == (5, 6) and metrics.samples_recorded == 5
    path = await rec.close()
    assert path is not None and path.suffix == ".mcap"
    assert await rec.wait_written(1, timeout_s=5.0) == metrics.demos == [path]
    log = await asyncio.to_thread(read_demo, path)
    assert log.demo_id == demo.demo_id and log.t_s.tolist() == pytest.approx(demo.t_s.tolist())
    assert log.meta["cell_id"] == "cellA" and not log.partial


async def test_recorder_cancel_forgets_the_samples_but_finishes_the_file(tmp_path: Path) -> None:
    rec, demo, _ = _recorder(tmp_path)
    rec.start()
    rec.on_joints(_sample(0, 100))
    rec.cancel()
    assert demo.t_s is None and not rec.recording
    (path,) = await rec.wait_written(1, timeout_s=5.0)
    assert path.exists() and rec.writer is None


async def test_signal_wakes_a_waiter_on_each_fire_until_the_predicate_holds() -> None:
    sig, count = Signal(), [0]

    async def bump() -> None:
        for _ in range(3):
            await asyncio.sleep(0)  # lets the waiter run between fires (a scheduling point, not a delay)
            count[0] += 1
            sig.fire()

    task = asyncio.create_task(bump())
    await sig.wait_until(lambda: count[0] == 3, timeout_s=2.0)
    await task
    with pytest.raises(TimeoutError):
        await sig.wait_until(lambda: False, timeout_s=0.01)


def test_decimator_keeps_the_rate_despite_jitter_and_restarts_on_time_going_back() -> None:
    d = PathDecimator(10.0)
    t = [i * 0.004 + (0.0015 if i % 3 == 0 else 0.0) for i in range(2500)]  # 250 Hz with jitter, 10 s
    kept = [x for x in t if d.keep(x)]
    assert 99 <= len(kept) <= 101
    assert d.keep(0.0)  # a new recording starts at 0
    assert not d.keep(0.05)
    with pytest.raises(ValueError):
        PathDecimator(0.0)


def test_sample_buffer_take_hands_over_every_sample_and_starts_empty() -> None:
    # past two doublings of the buffer, so take() shrinks a grown buffer, not the first one
    buf = SampleBuffer(capacity=16)
    q = np.arange(100 * 6, dtype=float).reshape(100, 6)
    for i in range(100):
        buf.append(i * 0.004, q[i])
    mid_t, mid_q = buf.since(40)
    t, qq = buf.take()
    assert t.shape == (100,) and qq.shape == (100, 6)
    assert np.array_equal(t, np.arange(100) * 0.004) and np.array_equal(qq, q)
    assert np.array_equal(mid_q, q[40:]) and mid_t[0] == t[40]  # an earlier since() copy is not disturbed
    assert len(buf) == 0 and buf.last_t is None
    buf.append(0.5, q[0])  # the next recording starts in a buffer of its own
    assert len(buf) == 1 and np.array_equal(qq, q)
