"""The pipeline's accuracy through the wire: the 100 Hz socket stream against the 250 Hz EGM stream.

``python -m smartweldd.bench.transport --cases 12 --seed 1`` builds benchmark cases (``smartweldd.bench.cases``,
operator model A) sampled at 250 Hz, plays each through the simulated controller (the scripted operator of
:class:`~smartweldd.sim.scenario.Scenario`) once per stream, receives it with the daemon's
:class:`~smartweldd.adapters.link.ControllerLink` over real TCP (socket: JOINTS, float32 joints, 10 ms) or UDP
(EGM: EgmRobot datagrams, float64 joints, 4 ms) on 127.0.0.1, keeps the samples between the two Down presses
as the daemon's recorder does, and runs the pipeline and the benchmark's scoring on what arrived. The 250 Hz
case itself, straight into the pipeline, is the reference (no wire). EGM needs the sim at speed 1 (4 ms of
simulated time per 4 ms servo tick); the socket runs at ``--socket-speed`` (10 ms of simulated time per tick).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smartweldd.adapters.link import ControllerLink, LinkDown
from smartweldd.bench.cases import build_case, case_specs
from smartweldd.bench.runner import MethodResult, run_ours
from smartweldd.config import Config
from smartweldd.errors import LinkError
from smartweldd.pipeline.recording import Recording, validate_recording
from smartweldd.protocol.constants import Button
from smartweldd.protocol.messages import ButtonEdge, Joints
from smartweldd.sim.controller import SimController
from smartweldd.sim.egm import free_udp_port
from smartweldd.sim.scenario import Scenario


@dataclass
class Received:
    rec: Recording
    lost: int


async def receive_demo(cfg: Config, scenario: Scenario, stream: str, speed: float) -> Received:
    """Play ``scenario`` on a sim and record what the link delivers between the two Down presses."""
    # generous liveness: this measures what arrives, not how fast a loss is noticed, and a loaded machine
    # stalls the one loop that runs the sim and the link for seconds
    link_cfg = cfg.link.model_copy(update={"stream": stream, "egm_port": free_udp_port(), "egm_bind": "127.0.0.1",
                                           "peer_timeout_s": 30.0, "heartbeat_s": 1.0, "connect_timeout_s": 10.0})
    scfg = cfg.model_copy(update={"link": link_cfg})
    t: list[int] = []
    q: list[tuple[float, ...]] = []
    downs = 0
    async with SimController(scfg, scenario, ports=(0, 0), speed_factor=speed, autostart_scenario=False) as sim, \
            ControllerLink(sim.link_config()) as link:
        await link.connected()
        await link.start_stream()
        sim.start_scenario()
        async with asyncio.timeout(scenario.duration_s / speed + 60.0):
            while downs < 2:
                ev = await link.next_event(30.0)
                if isinstance(ev, LinkDown):  # a press may be lost with the link: this play is not usable
                    raise LinkError(f"the link went down during the {stream} play: {ev.reason}")
                if isinstance(ev, ButtonEdge) and ev.button == Button.DOWN and ev.pressed:
                    downs += 1
                elif isinstance(ev, Joints) and downs == 1 and (not t or ev.t_ms > t[-1]):
                    t.append(ev.t_ms)
                    q.append(tuple(ev.joints_deg))
        lost = link.egm_stats.lost if stream == "egm" else link.stats.lost
    t_s = (np.asarray(t, dtype=float) - t[0]) / 1000.0
    return Received(validate_recording(t_s, np.asarray(q, dtype=float), source=f"<{stream}>"), lost)


def _line(name: str, r: MethodResult, n: int | None = None) -> str:
    ok = "correct" if r.correct else "WRONG: " + "; ".join(r.reasons[:2])
    extra = f", {n} samples" if n is not None else ""
    return f"  {name:>7}: {ok}, path deviation max {r.max_dev_mm:.3f} mm{extra}"


@dataclass
class Row:
    case: str
    results: dict[str, MethodResult]  #: "ref" (no wire), "socket", "egm"
    rate_hz: dict[str, float]
    lost: dict[str, int]


async def run(n: int, seed: int, socket_speed: float) -> list[Row]:
    cfg = Config()
    rows: list[Row] = []
    for spec in case_specs(n, seed):
        spec = type(spec)(spec.index, spec.family, spec.skill, 250.0, spec.seed, spec.pattern, spec.operator)
        case = build_case(spec)
        sc = Scenario(case.recording)
        t0 = time.perf_counter()
        for attempt in (1, 2):
            try:
                sock, egm = await asyncio.gather(receive_demo(cfg, sc, "socket", socket_speed),
                                                 receive_demo(cfg, sc, "egm", 1.0))
                break
            except (LinkError, TimeoutError) as exc:
                if attempt == 2:
                    raise
                print(f"{spec.name}: played again ({exc!r})", flush=True)
        wall = time.perf_counter() - t0
        got = {"socket": sock, "egm": egm}
        res = {"ref": await asyncio.to_thread(run_ours, case.recording, case.truth, cfg)}
        for k, r in got.items():
            res[k] = await asyncio.to_thread(run_ours, r.rec, case.truth, cfg)
        print(f"{spec.name} ({case.recording.duration_s:.1f} s, played in {wall:.0f} s):", flush=True)
        print(_line("250 Hz", res["ref"], len(case.recording.t_s)), flush=True)
        for k, r in got.items():
            print(_line(k, res[k], len(r.rec.t_s)) + f", {r.lost} lost", flush=True)
        rows.append(Row(spec.name, res, {k: r.rec.rate_hz for k, r in got.items()},
                        {k: r.lost for k, r in got.items()}))
    return rows


def _summary(rows: list[Row]) -> list[str]:
    out = ["| stream | cases | correct | path deviation p50 / max (mm) | received rate (Hz) | lost samples |",
           "|---|---|---|---|---|---|"]
    for key, label in (("ref", "no wire (the 250 Hz case)"), ("socket", "socket 100 Hz (TCP, float32)"),
                       ("egm", "EGM 250 Hz (UDP, float64)")):
        res = [r.results[key] for r in rows]
        ok = sum(x.correct for x in res)
        dev = np.array([x.max_dev_mm for x in res])
        rate = "250" if key == "ref" else f"{np.median([r.rate_hz[key] for r in rows]):.1f}"
        lost = "-" if key == "ref" else str(sum(r.lost[key] for r in rows))
        out.append(f"| {label} | {len(res)} | {ok}/{len(res)} | {np.median(dev):.3f} / {dev.max():.3f} | {rate} | "
                   f"{lost} |")
    return out


#: the heading of this benchmark's section in docs/accuracy.md; ``smartweldd bench`` carries it over
SECTION = "## Through the wire: the 100 Hz socket stream and the 250 Hz EGM stream"
#: the section it follows
AFTER = "## Per rate"


def _split(doc: str, heading: str) -> tuple[str, str, str]:
    """(before, the section from ``heading`` up to the next ``## `` heading, after); section "" if absent."""
    i = doc.find(heading + "\n")
    if i < 0:
        return doc, "", ""
    j = doc.find("\n## ", i + len(heading))
    j = len(doc) if j < 0 else j + 1
    return doc[:i], doc[i:j], doc[j:]


def put_section(doc: str, section: str) -> str:
    """``doc`` with :data:`SECTION` replaced by ``section``, or inserted after the per-rate section."""
    before, old, after = _split(doc, SECTION)
    if old:
        return before + section + after
    before, rate, after = _split(doc, AFTER)
    if not rate:
        return doc.rstrip("\n") + "\n\n" + section
    return before + rate + section + after


def carry_section(old_doc: str, new_doc: str) -> str:
    """``new_doc`` (a fresh ``smartweldd bench`` report) with the transport section of ``old_doc`` kept."""
    section = _split(old_doc, SECTION)[1]
    return put_section(new_doc, section) if section else new_doc


def section_markdown(rows: list[Row], command: str, wall_s: float, load: str) -> str:
    return "\n".join([
        SECTION, "",
        f"Reproduce with `{command}` (wall {wall_s:.0f} s, load average {load} on 2 cores). Model A cases at "
        "250 Hz, each played through the simulated controller twice and received by the daemon's link over "
        "real sockets on 127.0.0.1: the JOINTS frames of the socket stream (TCP, 10 ms, float32 joints) and "
        "the EgmRobot datagrams of EGM (UDP, 4 ms, float64 joints). The samples between the two Down presses "
        "go through the pipeline and the benchmark's scoring; \"no wire\" is the 250 Hz case itself.", "",
        *_summary(rows), "",
        "Per case: " + "; ".join(
            f"{r.case} " + "/".join(f"{r.results[k].max_dev_mm:.3f}" + ("" if r.results[k].correct else " WRONG")
                                    for k in ("ref", "socket", "egm"))
            for r in rows) + " (max path deviation in mm: no wire / socket / EGM).", "",
    ]) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m smartweldd.bench.transport", description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--socket-speed", type=float, default=2.5,
                    help="the socket sim's speed factor (10 ms of simulated time per 4 ms tick at 2.5)")
    ap.add_argument("--out", default="docs/accuracy.md", help="write the section into this file ('-' for none)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = asyncio.run(run(a.cases, a.seed, a.socket_speed))
    load = "/".join(f"{x:.1f}" for x in os.getloadavg())
    cmd = f"python -m smartweldd.bench.transport --cases {a.cases} --seed {a.seed} --socket-speed {a.socket_speed:g}"
    md = section_markdown(rows, cmd, time.perf_counter() - t0, load)
    print(md)
    if a.out != "-":
        out = Path(a.out)
        doc = out.read_text(encoding="utf-8") if out.exists() else ""
        tmp = out.with_suffix(out.suffix + ".part")
        tmp.write_text(put_section(doc, md), encoding="utf-8")
        tmp.replace(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
