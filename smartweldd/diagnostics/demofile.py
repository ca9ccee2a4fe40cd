"""Opening a demonstration MCAP for the diagnostics tools, and the config that reproduces its processing.

Shared by ``smartweldd replay``, ``plot`` and ``inspect`` and by :func:`~smartweldd.diagnostics.plots.
write_demo_plots`, so the three agree on what a usable file is and on which parameters reproduce it.

The config that reproduced a demonstration is the one recorded in it (``/demo/meta`` ``config``) with its
``pipeline`` section replaced by the parameters recorded with the move list (``/demo/processing`` ``params``:
these include any reprocess overrides). ``--config FILE`` replaces the recorded config by the file; ``--param
KEY=VALUE`` overrides single keys on top of either.
"""

from __future__ import annotations

import difflib
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from smartweldd.adapters.mcap import DemoLog, read_demo
from smartweldd.config import Config, PipelineConfig, load_config, parse_config
from smartweldd.errors import BadInputError, SmartweldError
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.recording import Recording

#: every MCAP file starts with these 8 bytes (MCAP spec, "Magic")
MCAP_MAGIC = b"\x89MCAP0\r\n"


def open_demo(path: str | Path) -> DemoLog:
    """Read a demonstration file, refusing what is not one with an error naming the file (exit 2).

    Accepts a finished ``.mcap`` and an unfinished ``.mcap.part`` (read up to its last flushed chunk).
    """
    p = Path(path)
    if not p.exists():
        raise BadInputError("no such file", path=str(p))
    if not p.is_file():
        raise BadInputError("not a file", path=str(p))
    name = p.name.lower()
    if not (name.endswith(".mcap") or name.endswith(".mcap.part")):
        hint = " (a CSV recording: use 'smartweldd process' or 'plot')" if name.endswith(".csv") else ""
        raise BadInputError(f"not an MCAP demonstration file: expected .mcap or .mcap.part{hint}",
                            path=str(p))
    with open(p, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise BadInputError("not an MCAP file (it does not start with the MCAP magic bytes)", path=str(p))
    return read_demo(p)


def _toml_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw  # a bare word: let pydantic judge it as a string


def apply_params(data: dict[str, Any], params: Sequence[str]) -> dict[str, Any]:
    """Set ``KEY=VALUE`` overrides in a config mapping (values parsed as TOML scalars).

    KEY is a pipeline key (``filter_window_s`` or ``pipeline.filter_window_s``; ``extra.NAME`` for
    ``pipeline.extra``) or ``SECTION.KEY`` of another section. An unknown key is a BadInputError naming it.
    """
    sections = set(Config.model_fields)
    for item in params:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise BadInputError(f"--param {item!r}: expected KEY=VALUE, e.g. pipeline.filter_window_s=0.5")
        parts = key.split(".")
        if parts[0] not in sections:
            parts = ["pipeline", *parts]
        section, rest = parts[0], parts[1:]
        model_fields = type(getattr(Config(), section)).model_fields
        if not rest or rest[0] not in model_fields or (len(rest) > 1 and rest[0] != "extra") \
                or (rest[0] == "extra" and len(rest) != 2):
            names = sorted(PipelineConfig.model_fields if section == "pipeline" else model_fields)
            close = difflib.get_close_matches(rest[-1] if rest else "", names, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise BadInputError(f"--param {item!r}: unknown {section} key {key!r} ({hint}known: "
                                f"{', '.join(names)})")
        node = data.setdefault(section, {})
        if rest[0] == "extra":
            node = node.setdefault("extra", {})
            rest = rest[1:]
        node[rest[0]] = _toml_value(raw.strip())
    return data


def demo_config(demo: DemoLog, config_path: str | Path | None = None, params: Sequence[str] = ()) -> Config:
    """The config that reproduces ``demo``'s processing, or ``config_path``'s, plus ``params`` overrides."""
    if config_path is not None:
        data = load_config(config_path).model_dump(mode="json")
        source = str(config_path)
    else:
        data = dict(demo.config)
        if demo.params:
            data["pipeline"] = dict(demo.params)
        source = f"{demo.path} (recorded config)"
    data = apply_params(data, params)
    # no environment overrides here: a replay must not depend on the shell it runs in
    return parse_config(data, source=source, environ={})


def record_demo(data_dir: str | Path, demo_id: str, rec: Recording, pattern: Pattern, cfg: Config, *,
                cell_id: str = "cell1", buttons: bool = True) -> Path:
    """Write a demonstration MCAP from a recording the way the daemon does, and return its path.

    The button presses and state transitions of one thesis cycle (3.1: up = lead-through on, down = start,
    down = stop), every joint sample, the processing record (parameters and pattern), the move list of
    :func:`smartweldd.pipeline.process.process` and its diagnostics. Used by the tests of replay/plot/inspect
    and to turn a CSV demonstration (e.g. bench-public) into a file Foxglove and these tools open.
    """
    import time

    from smartweldd.adapters.mcap import DemoWriter
    from smartweldd.pipeline.process import process

    w = DemoWriter(data_dir, demo_id, meta={"cell_id": cell_id, "source": rec.source,
                                            "config": cfg.model_dump(mode="json")},
                   model=cfg.robot.model())
    t0 = float(rec.t_s[0])
    end = float(rec.t_s[-1]) - t0  # the demonstration clock starts at the first sample
    if buttons:
        w.add_button("up", True, t_s=-2.0)
        w.add_button("up", False, t_s=-1.9)
        w.add_transition("idle", "lead_through", "button_up", t_s=-1.9)
        w.add_button("down", True, t_s=0.0)
        w.add_button("down", False, t_s=0.1)
        w.add_transition("lead_through", "recording", "button_down", t_s=0.0)
    for t, q in zip(rec.t_s, rec.q_deg, strict=True):
        w.add_joints(float(t) - t0, q)
    if buttons:
        w.add_button("down", True, t_s=end)
        w.add_button("down", False, t_s=end + 0.05)
        w.add_transition("recording", "processing", "button_down", t_s=end)
    clock = time.perf_counter()
    try:
        result = process(rec, pattern, cfg)
    except SmartweldError as exc:
        w.add_processing(params=cfg.pipeline.model_dump(mode="json"), pattern=pattern.to_dict(), ok=False,
                         error=str(exc), duration_s=time.perf_counter() - clock)
        w.add_transition("processing", "fault", "processing_failed", reason=str(exc), t_s=end + 0.1)
        return w.finish()
    dur = time.perf_counter() - clock
    w.add_processing(params=cfg.pipeline.model_dump(mode="json"), pattern=pattern.to_dict(), ok=True,
                     duration_s=dur)
    w.add_movelist(result.movelist.to_dict())
    w.add_diagnostics(result.seam.diagnostics)
    w.add_transition("processing", "ready", "processed", t_s=end + dur)
    return w.finish()
