"""Opening a demonstration MCAP for the diagnostics tools, and the config that reproduces its processing.

Shared by ``smartweldd replay``, ``plot`` and ``inspect`` and by :func:`~smartweldd.diagnostics.plots.
write_demo_plots`, so the three agree on what a usable file is and on which parameters reproduce it.

The config that reproduced a demonstration is the one recorded in it (``/demo/meta`` ``config``) with its
``pipeline`` section replaced by the parameters recorded with the move list (``/demo/processing`` ``params``:
these include any reprocess overrides). ``--config FILE`` replaces the recorded config by the file; ``--param
KEY=VALUE`` overrides single keys on top of either.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from smartweldd.adapters.mcap_log import DemoLog, read_demo
from smartweldd.config import Config, PipelineConfig, load_config, parse_config
from smartweldd.errors import BadInputError

#: every MCAP file starts with these 8 bytes (MCAP spec, "Magic")
MCAP_MAGIC = b"\x89MCAP0\r\n"


def is_partial_name(path: Path) -> bool:
    return path.name.lower().endswith(".mcap.part")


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
            known = ", ".join(sorted(PipelineConfig.model_fields)) if section == "pipeline" else \
                ", ".join(sorted(model_fields))
            raise BadInputError(f"--param {item!r}: unknown {section} key {key!r} (known: {known})", key=key)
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
