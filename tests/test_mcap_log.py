"""MCAP demonstration logs: written, read back, Foxglove-readable, and recoverable after a kill -9."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from smartweldd.adapters.mcap_log import (
    MOVE_COLOURS,
    DemoWriter,
    read_demo,
    read_recording,
    recover,
)
from smartweldd.adapters.recording_io import load_csv, load_recording
from smartweldd.errors import RecordingError
from smartweldd.kinematics import fk_pose
from smartweldd.movelist import Move, MoveList, RobTarget

BENCH = Path(__file__).parent / "data" / "bench"
DOWN = (0.0, 1.0, 0.0, 0.0)  # tool z along base -z


def _movelist() -> MoveList:
    def rt(x: float, y: float, z: float) -> RobTarget:
        return RobTarget((x, y, z), DOWN, (0, 0, 0, 0))

    moves = (
        Move("MoveJ", "approach", 1, rt(500, 0, 150)),
        Move("MoveL", "approach", 1, rt(500, 0, 100)),
        Move("MoveL", "weld", 1, rt(550, 0, 100)),
        Move("MoveC", "weld", 1, rt(600, 50, 100), via=rt(585.355, 14.645, 100)),
        Move("MoveL", "depart", 1, rt(600, 50, 150)),
    )
    return MoveList(8.2, "cw", (0.0, 0.0, 30.0, 0.0, 60.0, -180.0), moves)


def _write(tmp: Path, n: int | None = None) -> tuple[Path, np.ndarray, np.ndarray]:
    rec = load_csv(BENCH / "c001_slot" / "demo.csv")
    t, q = rec.t_s[:n], rec.q_deg[:n]
    w = DemoWriter(tmp, "20261214T050000Z-demo", meta={"cell_id": "cellA", "config": {"pipeline": {"x": 1}}})
    w.add_button("down", True, t_s=0.0)
    w.add_transition("lead_through", "recording", "down_button", t_s=0.0)
    for ti, qi in zip(t, q, strict=True):
        w.add_joints(float(ti), qi, ctrl_ms=int(ti * 1000))
    w.add_button("down", True, t_s=float(t[-1]))
    w.add_transition("recording", "processing", "down_button", t_s=float(t[-1]))
    pattern = json.loads((BENCH / "c001_slot" / "pattern.json").read_text())
    w.add_processing(
        params={"fit_tol_mm": 0.35, "min_line_mm": 10.0}, pattern=pattern, ok=True, duration_s=0.05
    )
    w.add_movelist(_movelist().to_dict())
    w.add_diagnostics(
        {
            "filtered_path_mm": np.column_stack([t, t, t])[:50] * 10.0,
            "segments": [{"kind": "line"}],
            "circles": [{"center_mm": np.array([1.0, 2.0]), "radius_mm": np.float64(12.5)}],
            "nan": float("nan"),
        }
    )
    path = w.finish()
    return path, t, q


def test_round_trip(tmp_path: Path) -> None:
    path, t, q = _write(tmp_path)
    assert path.name == "20261214T050000Z-demo.mcap" and path.exists()
    assert not (tmp_path / "20261214T050000Z-demo.mcap.part").exists()
    log = read_demo(path)
    assert not log.partial and not log.recovered
    assert log.demo_id == "20261214T050000Z-demo"
    np.testing.assert_array_equal(log.t_s, t)  # JSON floats round-trip exactly
    np.testing.assert_array_equal(log.q_deg, q)
    assert log.ctrl_ms[:3] == [int(x * 1000) for x in t[:3]]
    pos, quat = fk_pose(q)
    np.testing.assert_allclose(log.tcp_mm, pos, atol=1e-9)
    np.testing.assert_allclose(log.tcp_quat_wxyz, quat, atol=1e-12)
    assert [(b.button, b.pressed) for b in log.buttons] == [("down", True), ("down", True)]
    assert [(x.from_state, x.to_state) for x in log.transitions] == [
        ("lead_through", "recording"),
        ("recording", "processing"),
    ]
    assert MoveList.from_dict(log.movelist) == _movelist()
    assert log.params == {"fit_tol_mm": 0.35, "min_line_mm": 10.0}
    assert log.pattern is not None and len(log.pattern["workpieces"]) == 3
    assert log.config == {"pipeline": {"x": 1}} and log.meta["cell_id"] == "cellA"
    assert log.diagnostics is not None and log.diagnostics["circles"][0]["radius_mm"] == 12.5
    assert log.diagnostics["nan"] is None
    assert any("recording -> processing" in x.message for x in log.logs)
    rec = read_recording(path)
    np.testing.assert_array_equal(rec.q_deg, q)
    np.testing.assert_array_equal(load_recording(path).t_s, t)  # the pipeline's loader reads it too


def test_foxglove_channels(tmp_path: Path) -> None:
    path, t, _ = _write(tmp_path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        schemas = {s.id: s for s in summary.schemas.values()}
        by_topic = {c.topic: (c, schemas[c.schema_id]) for c in summary.channels.values()}
        for topic, name in [
            ("/tf", "foxglove.FrameTransform"),
            ("/log", "foxglove.Log"),
            ("/scene/program", "foxglove.SceneUpdate"),
        ]:
            ch, sc = by_topic[topic]
            assert (ch.message_encoding, sc.encoding, sc.name) == ("json", "jsonschema", name)
            assert json.loads(sc.data)["title"] == name
        counts = summary.statistics.channel_message_counts
        assert counts[by_topic["/demo/joints"][0].id] == len(t) == counts[by_topic["/tf"][0].id]
        scene = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=["/scene/program"])]
    lines = scene[0]["entities"][0]["lines"]
    assert [ln["color"] for ln in lines] == [MOVE_COLOURS[m.kind] for m in _movelist().moves]
    assert lines[3]["color"] == {"r": 0.0, "g": 0.65, "b": 0.0, "a": 1.0}  # the MoveC is green
    assert len(lines[3]["points"]) > 10  # drawn as an arc, not a chord
    ts = scene[0]["entities"][0]["timestamp"]
    assert set(ts) == {"sec", "nsec"} and ts["sec"] > 1_700_000_000


def test_read_errors(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="no such recording"):
        read_recording(tmp_path / "missing.mcap")
    w = DemoWriter(tmp_path, "empty")
    w.add_log("info", "nothing recorded")
    path = w.finish()
    with pytest.raises(RecordingError, match="no joint samples") as ei:
        read_recording(path)
    assert str(path) in str(ei.value)


_CRASHER = """
import sys, time, os
from smartweldd.adapters.mcap_log import DemoWriter
w = DemoWriter(sys.argv[1], "crashed", flush_interval_s=0.2)
t0 = time.monotonic()
i = 0
while True:
    w.add_joints(i / 250, [10.0 + i * 0.01, 20, 30, 0, 60, -180])
    i += 1
    if i == 250 * 3:
        print("flushed", flush=True)
    time.sleep(0.004)  # time passes: a 250 Hz stream
"""


def test_kill_9_then_recover(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", _CRASHER, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "flushed"
        time.sleep(0.5)  # at least two flushes after the 750th sample
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    part = tmp_path / "crashed.mcap.part"
    assert part.exists() and not (tmp_path / "crashed.mcap").exists()
    with open(part, "rb") as f, pytest.raises(Exception):  # noqa: B017 - the plain reader needs the footer
        list(make_reader(f).iter_messages())
    partial = read_demo(part)
    assert partial.partial and len(partial.t_s) >= 750
    assert recover(tmp_path) == [tmp_path / "crashed.mcap"]
    assert not part.exists()
    log = read_demo(tmp_path / "crashed.mcap")
    assert log.recovered and len(log.t_s) == len(partial.t_s)
    np.testing.assert_array_equal(log.q_deg[:, 0], 10.0 + np.arange(len(log.t_s)) * 0.01)
    with open(tmp_path / "crashed.mcap", "rb") as f:  # indexed now: the seeking reader works
        assert make_reader(f).get_summary() is not None
    assert recover(tmp_path) == []


def test_recover_unreadable_part_is_set_aside(tmp_path: Path) -> None:
    (tmp_path / "junk.mcap.part").write_bytes(b"not an mcap file at all")
    assert recover(tmp_path) == []
    assert (tmp_path / "junk.mcap.broken").exists() and not (tmp_path / "junk.mcap.part").exists()


def test_60_s_of_samples_at_250_hz_all_reach_the_file(tmp_path: Path) -> None:
    w = DemoWriter(tmp_path, "speed")
    q = [10.0, 20, 30, 0, 60, -180]
    for i in range(15000):  # 60 s at 250 Hz, queued to the writer thread without blocking the caller
        w.add_joints(i / 250, q)
    w.finish()
    assert len(read_demo(w.path).t_s) == 15000  # the cost per call is a benchmark figure (bench.looplag)


def test_diagnostics_json_from_arrays_matches_the_plain_conversion() -> None:
    from smartweldd.adapters.mcap.schemas import dumps, dumps_arrays, jsonable

    rng = np.random.default_rng(3)
    path = rng.normal(size=(500, 3)) * 100
    diag = {
        "filtered_path_mm": path,
        "every_other": path[::2, 1],  # not contiguous: goes through jsonable
        "speed": np.array([1.5, np.nan, np.inf, -2.0]),
        "flags": np.array([True, False]),
        "count": np.int64(7),
        "nested": {1: (np.float64(0.25), "a"), "b": [np.arange(3)]},
        "none": None,
    }
    assert json.loads(dumps_arrays(diag)) == json.loads(dumps(jsonable(diag)))
    assert json.loads(dumps_arrays(diag))["speed"] == [1.5, None, None, -2.0]
