"""Every ``foxglove.*`` message of a simulated weld cycle (what ``make run`` does) is valid against the official
Foxglove JSON schemas (tests/data/foxglove, from the npm package ``@foxglove/schemas``), and the schema each
file embeds for those channels is the official one."""

from __future__ import annotations

import asyncio
import json
from collections import Counter
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from smartweldd.adapters.mcap import TOPICS
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config, load_config

REPO = Path(__file__).resolve().parents[1]
OFFICIAL = {p.stem: json.loads(p.read_text()) for p in (REPO / "tests" / "data" / "foxglove").glob("*.json")}


def sim_cycle_config(tmp_path: Path) -> Config:
    """config/sim.toml as ``make run`` uses it (pattern of three workpieces), plots off, data in tmp_path, and a
    link liveness timeout that a loaded CI machine cannot trip (this test is about the files, not the link)."""
    cfg = load_config(REPO / "config" / "sim.toml", environ={})
    pattern = str(REPO / str(cfg.daemon.pattern_file))
    return cfg.model_copy(update={
        "daemon": cfg.daemon.model_copy(update={"data_dir": str(tmp_path), "write_plots": False,
                                                "pattern_file": pattern}),
        "link": cfg.link.model_copy(update={"heartbeat_s": 0.5, "peer_timeout_s": 5.0})})


def validate_mcap(path: Path) -> Counter[str]:
    """Validate every foxglove.* message of ``path``; returns the count per schema name."""
    validators = {name: jsonschema.Draft202012Validator(schema) for name, schema in OFFICIAL.items()}
    seen: Counter[str] = Counter()
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages(log_time_order=False):
            assert schema is not None, channel.topic
            if not schema.name.startswith("foxglove."):
                continue
            assert schema.name in validators, f"{channel.topic}: no official schema {schema.name} vendored"
            assert json.loads(schema.data) == OFFICIAL[schema.name], f"{channel.topic}: embedded schema differs"
            errors = sorted(validators[schema.name].iter_errors(json.loads(msg.data)), key=str)
            assert not errors, f"{path.name} {channel.topic} ({schema.name}): {errors[0].message} at " \
                               f"{list(errors[0].absolute_path)}"
            seen[schema.name] += 1
    return seen


def _validate_dir(d: Path) -> tuple[list[Path], Counter[str]]:
    files = sorted(d.glob("*.mcap"))
    seen: Counter[str] = Counter()
    for f in files:
        seen += validate_mcap(f)
    return files, seen


def test_the_official_schemas_are_vendored() -> None:
    assert set(OFFICIAL) == {"foxglove.FrameTransform", "foxglove.Log", "foxglove.SceneUpdate"}
    entity = OFFICIAL["foxglove.SceneUpdate"]["properties"]["entities"]["items"]
    assert {"arrows", "cubes", "lines", "models", "metadata", "frame_locked"} <= set(entity["required"])


def test_the_validator_catches_a_scene_entity_without_its_primitive_arrays() -> None:
    """Proof the check can fail: the entity shape written before issue 13 (lines only) is invalid."""
    old = {"deletions": [], "entities": [{"timestamp": {"sec": 1, "nsec": 0}, "frame_id": "base", "id": "p",
                                          "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
                                          "metadata": [], "lines": []}]}
    with pytest.raises(jsonschema.ValidationError, match="arrows"):
        jsonschema.validate(old, OFFICIAL["foxglove.SceneUpdate"])


async def test_every_foxglove_message_of_a_sim_cycle_is_valid(tmp_path: Path) -> None:
    # the demonstration's file is complete once its processing ends (execution writes nothing more into it),
    # so the cycle stops there
    async with sim_cell(sim_cycle_config(tmp_path), data_dir=str(tmp_path)) as (_sim, daemon):
        await daemon.demos_written(1, timeout_s=60.0)
    files, seen = await asyncio.to_thread(_validate_dir, tmp_path)
    assert files and files == sorted(daemon.metrics.demos)
    # the recording's torch transforms, the program and filtered-path scenes, and the log lines are all there
    assert seen["foxglove.FrameTransform"] == daemon.metrics.samples_recorded > 100
    assert seen["foxglove.SceneUpdate"] >= 2 and seen["foxglove.Log"] >= 5


def _topics_named(node: object) -> set[str]:
    """Every channel a layout refers to: topic settings keys and message paths (``/topic.field[i]``)."""
    out: set[str] = set()
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "topics" and isinstance(v, dict):
                out |= set(v)
            elif k in ("value", "topicToRender", "followTf") and isinstance(v, str) and v.startswith("/"):
                out.add(v.split(".")[0])
            out |= _topics_named(v)
    elif isinstance(node, list):
        for v in node:
            out |= _topics_named(v)
    return out


def test_the_foxglove_layout_names_only_channels_the_daemon_writes() -> None:
    layout = json.loads((REPO / "docs" / "foxglove-layout.json").read_text())
    named = _topics_named(layout["content"])
    assert {"/scene/program", "/demo/joints", "/log", "/cell/transitions"} <= named
    assert named <= set(TOPICS), named - set(TOPICS)
    panels = json.dumps(layout)
    assert all(f'"panelType": "{p}"' in panels for p in ("ThreeDee", "Plot", "Log"))
