"""Reading a demonstration file (also a ``.part`` up to its last flush) and recovering leftover ``.part`` files;
see :mod:`smartweldd.adapters.mcap` for the format and :class:`DemoLog` for what a reader gets."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from smartweldd.adapters.mcap.schemas import PART, SUFFIX
from smartweldd.adapters.mcap.writer import McapSink
from smartweldd.errors import RecordingError
from smartweldd.pipeline.recording import Recording, validate_recording


@dataclass(frozen=True)
class ButtonEvent:
    t_s: float
    button: str
    pressed: bool


@dataclass(frozen=True)
class Transition:
    t_s: float
    from_state: str
    to_state: str
    event: str
    reason: str | None


@dataclass(frozen=True)
class LogLine:
    t_s: float
    level: int
    message: str


@dataclass
class DemoLog:
    """Everything one demonstration file holds (see the module docstring)."""

    path: Path
    demo_id: str
    t_s: np.ndarray
    q_deg: np.ndarray
    ctrl_ms: list[int | None]
    tcp_mm: np.ndarray
    tcp_quat_wxyz: np.ndarray
    buttons: list[ButtonEvent] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    logs: list[LogLine] = field(default_factory=list)
    movelist: dict[str, Any] | None = None
    diagnostics: dict[str, Any] | None = None
    processing: dict[str, Any] | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    partial: bool = False
    recovered: bool = False

    @property
    def params(self) -> dict[str, Any]:
        return dict((self.processing or {}).get("params") or {})

    @property
    def pattern(self) -> dict[str, Any] | None:
        p = (self.processing or {}).get("pattern")
        return dict(p) if p is not None else None

    @property
    def config(self) -> dict[str, Any]:
        return dict(self.meta.get("config") or {})

    def recording(self) -> Recording:
        return validate_recording(self.t_s, self.q_deg, source=str(self.path))


def _iter_raw(path: Path) -> tuple[list[tuple[str, str, int, bytes]], bool, dict[str, dict[str, str]]]:
    """(topic, schema name, log_time, data) in file order, whether it was read without an index, metadata."""
    out: list[tuple[str, str, int, bytes]] = []
    with open(path, "rb") as f:
        if not path.name.endswith(PART):
            try:
                reader = make_reader(f)
                meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
                for schema, channel, msg in reader.iter_messages(log_time_order=False):
                    out.append((channel.topic, schema.name if schema else "", msg.log_time, msg.data))
                return out, False, meta
            except (McapError, EOFError, ValueError, KeyError, OSError, AssertionError):
                out.clear()
                f.seek(0)
        try:
            for schema, channel, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
                out.append((channel.topic, schema.name if schema else "", msg.log_time, msg.data))
        except Exception:
            pass
    return out, True, {}


def read_demo(path: str | Path) -> DemoLog:
    """Read a demonstration file (finished ``.mcap``, or a ``.part`` up to its last flush)."""
    p = Path(path)
    if not p.exists():
        raise RecordingError("no such recording", path=str(p))
    raw, partial, meta_records = _iter_raw(p)
    t: list[float] = []
    q: list[list[float]] = []
    ctrl: list[int | None] = []
    tcp: list[list[float]] = []
    quat: list[list[float]] = []
    log = DemoLog(
        path=p,
        demo_id=p.name.split(".")[0],
        t_s=np.zeros(0),
        q_deg=np.zeros((0, 6)),
        ctrl_ms=[],
        tcp_mm=np.zeros((0, 3)),
        tcp_quat_wxyz=np.zeros((0, 4)),
        partial=partial,
    )
    for topic, _schema, _ns, data in raw:
        try:
            body = json.loads(data)
        except ValueError:
            continue
        if topic == "/demo/joints":
            t.append(float(body["t_s"]))
            q.append([float(x) for x in body["q_deg"]])
            ctrl.append(body.get("ctrl_ms"))
        elif topic == "/tf":
            tr, ro = body["translation"], body["rotation"]
            tcp.append([tr["x"] * 1000, tr["y"] * 1000, tr["z"] * 1000])
            quat.append([ro["w"], ro["x"], ro["y"], ro["z"]])
        elif topic == "/cell/buttons":
            log.buttons.append(ButtonEvent(float(body["t_s"]), body["button"], bool(body["pressed"])))
        elif topic == "/cell/transitions":
            log.transitions.append(
                Transition(float(body["t_s"]), body["from"], body["to"], body["event"], body.get("reason"))
            )
        elif topic == "/log":
            ts = body.get("timestamp", {})
            log.logs.append(
                LogLine(
                    ts.get("sec", 0) + ts.get("nsec", 0) / 1e9,
                    int(body.get("level", 2)),
                    str(body.get("message", "")),
                )
            )
        elif topic == "/demo/movelist":
            log.movelist = body
        elif topic == "/demo/diagnostics":
            log.diagnostics = body
        elif topic == "/demo/processing":
            log.processing = body
        elif topic == "/demo/meta":
            log.meta = body
            log.demo_id = str(body.get("demo_id", log.demo_id))
    log.t_s = np.asarray(t, dtype=float).reshape(-1)
    log.q_deg = np.asarray(q, dtype=float).reshape(-1, 6)
    log.ctrl_ms = ctrl
    log.tcp_mm = np.asarray(tcp, dtype=float).reshape(-1, 3)
    log.tcp_quat_wxyz = np.asarray(quat, dtype=float).reshape(-1, 4)
    log.recovered = "smartweld.recovered" in meta_records
    if log.recovered:
        log.partial = True
    return log


def read_recording(path: str | Path) -> Recording:
    """The joint samples of a demonstration file as a validated Recording (RecordingError if unusable)."""
    log = read_demo(path)
    if len(log.t_s) == 0:
        raise RecordingError("the file holds no joint samples (/demo/joints)", path=str(log.path))
    return log.recording()


def recover(data_dir: str | Path) -> list[Path]:
    """Rewrite every leftover ``*.mcap.part`` in ``data_dir`` into a finished, indexed ``.mcap``.

    Messages up to the last flush are kept, with their original schemas and topics; the file gets an MCAP
    metadata record ``smartweld.recovered``. Returns the recovered paths. A file with nothing readable is
    renamed ``.mcap.broken`` (kept for a person, never reread).
    """
    d = Path(data_dir)
    out: list[Path] = []
    if not d.is_dir():
        return out
    for part in sorted(d.glob(f"*{SUFFIX}{PART}")):
        final = part.with_name(part.name[: -len(PART)])
        raw: list[tuple[str, str, int, bytes, bytes]] = []
        with open(part, "rb") as f:
            try:
                for schema, channel, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
                    raw.append(
                        (
                            channel.topic,
                            schema.name if schema else "",
                            msg.log_time,
                            msg.data,
                            schema.data if schema else b"",
                        )
                    )
            except Exception:
                pass
        if not raw:
            os.replace(part, part.with_name(part.name[: -len(PART)] + ".broken"))
            continue
        tmp = part.with_name(part.name + ".tmp")
        with open(tmp, "wb") as f:
            sink = McapSink(f)
            for topic, schema_name, ns, data, schema_data in raw:
                sink.channel(topic, schema_name, schema_data)
                sink.write(topic, ns, data)
            sink.w.add_metadata(
                "smartweld.recovered",
                {
                    "from": part.name,
                    "messages": str(len(raw)),
                    "recovered_utc": datetime.now(UTC).isoformat(),
                },
            )
            sink.w.finish()
        os.replace(tmp, final)
        part.unlink()
        out.append(final)
    return out
