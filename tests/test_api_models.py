"""The API payload models, key expressions and the generated reference docs/api.md (no network)."""

from __future__ import annotations

import copy
import json
import re
import typing
from datetime import UTC, datetime
from pathlib import Path

import pytest
import zenoh
from pydantic import ValidationError

from smartweldd.api import docgen
from smartweldd.api.keys import TOPICS, CellKeys, cell_id_of, check_cell_id, check_prefix, topic_of
from smartweldd.api.models import (
    CELL_STATES,
    COMMANDS,
    ERROR_CODES,
    PAYLOADS,
    AbortRequest,
    ErrorCode,
    ErrorInfo,
    ErrorReply,
    ExecuteRequest,
    MoveListMsg,
    Progress,
    Reply,
    SetPatternRequest,
    Status,
    error_reply,
    parse_command,
    parse_reply,
)
from smartweldd.cell.machine import State
from smartweldd.errors import (
    BadInputError,
    Infeasibility,
    InfeasibleError,
    LinkError,
    ProcessingError,
    StateError,
)
from smartweldd.movelist import MoveList

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


@pytest.mark.parametrize("model", PAYLOADS, ids=lambda m: m.__name__)
def test_example_validates_and_round_trips(model: type) -> None:
    obj = model.model_validate(model.EXAMPLE)
    wire = obj.to_json_bytes()
    assert model.model_validate_json(wire) == obj
    assert json.loads(wire) == json.loads(json.dumps(json.loads(wire)))  # plain JSON, no NaN


@pytest.mark.parametrize("model", PAYLOADS, ids=lambda m: m.__name__)
def test_unknown_keys_are_errors(model: type) -> None:
    with pytest.raises(ValidationError, match="extra"):
        model.model_validate({**model.EXAMPLE, "surprise": 1})


def test_schema_ids_are_unique_and_form_zenoh_encodings() -> None:
    ids = [m.SCHEMA for m in PAYLOADS]
    assert len(set(ids)) == len(ids)
    for sid in ids:
        assert re.fullmatch(r"smartweld\.[A-Za-z.]+/\d+", sid), sid
        assert str(zenoh.Encoding.APPLICATION_JSON.with_schema(sid)) == f"application/json;{sid}"


def test_states_are_the_state_machines() -> None:
    assert set(CELL_STATES) == {s.value for s in State}


def test_error_code_table_covers_the_literal() -> None:
    assert list(ERROR_CODES) == list(typing.get_args(ErrorCode))


def test_status_needs_aware_times_and_a_known_state() -> None:
    base = {"cell_id": "cell1", "state": "idle", "since": datetime.now(UTC), "controller_link": "up"}
    st = Status.model_validate(base)
    assert st.stamp.tzinfo is not None and st.age_s == 0.0 and st.version
    assert json.loads(st.to_json_bytes())["since"].endswith("Z")
    with pytest.raises(ValidationError, match="timezone"):
        Status.model_validate({**base, "since": datetime(2026, 1, 1)})
    with pytest.raises(ValidationError, match="state"):
        Status.model_validate({**base, "state": "welding"})
    with pytest.raises(ValidationError, match="cell_id"):
        Status.model_validate({**base, "cell_id": "cell/1"})
    with pytest.raises(ValidationError):
        Status.model_validate({**base, "age_s": float("nan")})


def test_progress_counts_are_in_range() -> None:
    p = Progress.model_validate(Progress.EXAMPLE)
    assert p.fraction == pytest.approx(7 / 24)
    with pytest.raises(ValidationError, match="beyond moves"):
        Progress.model_validate({**Progress.EXAMPLE, "move": 25})
    with pytest.raises(ValidationError, match="beyond workpieces"):
        Progress.model_validate({**Progress.EXAMPLE, "workpiece": 4})
    with pytest.raises(ValidationError):
        Progress.model_validate({**Progress.EXAMPLE, "move": 0})


def test_movelist_message_carries_the_file_format_exactly() -> None:
    ml = MoveListMsg.model_validate(MoveListMsg.EXAMPLE).to_movelist()
    ml = MoveList(ml.speed_mm_s, ml.direction, ml.home_joints_deg, ml.moves, {"source": "demo.csv"})
    msg = MoveListMsg.from_movelist(ml, "d1")
    wire = json.loads(msg.to_json_bytes())
    assert wire == {"demo_id": "d1", "movelist": ml.to_dict()}
    assert "via" not in wire["movelist"]["moves"][0]  # no "via": null added to a MoveJ
    assert MoveListMsg.model_validate_json(msg.to_json_bytes()).to_movelist() == ml


def test_movelist_message_rejects_what_the_file_parser_rejects() -> None:
    bad = copy.deepcopy(MoveListMsg.EXAMPLE)
    bad["movelist"]["moves"][1]["target"]["quat_wxyz"] = [1.0, 1.0, 0.0, 0.0]
    with pytest.raises(ValidationError, match="move 1 target: quat_wxyz is not a unit quaternion"):
        MoveListMsg.model_validate(bad)
    bad = copy.deepcopy(MoveListMsg.EXAMPLE)
    bad["movelist"]["moves"][0]["code"] = 1  # a MoveJ is code 3
    with pytest.raises(ValidationError, match="does not match kind MoveJ"):
        MoveListMsg.model_validate(bad)


def test_parse_command_accepts_empty_payloads_and_examples() -> None:
    assert parse_command("abort", b"") == AbortRequest()
    assert parse_command("abort", None) == AbortRequest()
    assert parse_command("execute", b'{"confirm": true}') == ExecuteRequest(confirm=True)
    for name, model in COMMANDS.items():
        assert type(parse_command(name, json.dumps(model.EXAMPLE))) is model
    pat = parse_command("set_pattern", Path(__file__).parent.joinpath(
        "data/bench/c001_slot/pattern.json").read_text())  # a pattern.json file is a valid request
    assert isinstance(pat, SetPatternRequest) and len(pat.workpieces) == 3


@pytest.mark.parametrize(("name", "payload", "key", "words"), [
    ("execute", "{}", "confirm", 'needs {"confirm": true}'),
    ("execute", '{"confirm": "yes"}', "confirm", "Input should be True"),
    ("abort", '{"now": true}', "now", "unknown field"),
    ("set_pattern", '{"workpieces": [{"x_mm": 0, "y_mm": 0}]}', "workpieces.0.rz_deg", "required"),
    ("reprocess", '{"params": {"fit_tol_mm": Infinity}}', None, "not valid JSON"),
    ("reprocess", '{"params": {"fit_tol_mm": 1e999}}', "params.fit_tol_mm", "finite"),
    ("home", '"home"', None, "JSON object"),
    ("weld", "{}", None, "unknown command"),
])
def test_parse_command_names_the_field(name: str, payload: str, key: str | None, words: str) -> None:
    with pytest.raises(BadInputError) as info:
        parse_command(name, payload)
    assert info.value.key == key and words in info.value.message


@pytest.mark.parametrize(("exc", "code"), [
    (StateError("idle", "execute", "no move list"), "rejected"),
    (InfeasibleError([Infeasibility("joint_limit", 3, joint=5, value_deg=181.0)]), "infeasible"),
    (BadInputError("pattern off the table", key="workpieces"), "bad_input"),
    (LinkError("controller lost"), "link"),
    (ProcessingError("no movement"), "failed"),
    (TimeoutError(), "timeout"),
    (ZeroDivisionError("oops"), "internal"),
])
def test_error_reply_maps_exceptions(exc: BaseException, code: str) -> None:
    err = error_reply("execute", exc)
    assert err.ok is False and err.error.code == code and err.error.reason
    if isinstance(exc, StateError):
        assert err.error.state == "idle" and "no move list" in err.error.reason
    if isinstance(exc, InfeasibleError):
        assert "J5" in err.error.reason


def test_parse_reply_tells_the_kinds_apart() -> None:
    ok = parse_reply(Reply(command="home", message="homing").to_json_bytes())
    assert isinstance(ok, Reply) and ok.message == "homing"
    bad = parse_reply(ErrorReply(command="home", error=ErrorInfo(code="link", reason="down")).to_json_bytes())
    assert isinstance(bad, ErrorReply) and bad.error.code == "link"


def test_cell_keys() -> None:
    k = CellKeys("plant/hall2", "cell-7")
    assert [k.topic(t) for t in TOPICS] == [f"plant/hall2/cell-7/{t}" for t in TOPICS]
    assert k.alive == "plant/hall2/cell-7/alive"
    assert k.cmd("set_pattern") == "plant/hall2/cell-7/cmd/set_pattern"
    every = CellKeys.any_cell("smartweld")
    assert every.status == "smartweld/*/status"
    with pytest.raises(BadInputError, match="one cell"):
        every.cmd("execute")
    for key in [k.status, k.alive, k.cmd("execute"), every.status]:
        zenoh.KeyExpr(key)  # Zenoh itself accepts every key we make
    assert cell_id_of("plant/hall2", "plant/hall2/cell-7/status") == "cell-7"
    assert cell_id_of("smartweld", "other/cell1/status") is None
    assert cell_id_of("smartweld", "smartweldx/cell1/status") is None
    assert topic_of("smartweld", "smartweld/cell1/cmd/home") == "cmd/home"


@pytest.mark.parametrize("prefix", ["", "/smartweld", "smartweld/", "a//b", "a$b", "a/*", "a/**", "a b",
                                    "a?b", "a#b", "a/../b"])
def test_bad_prefixes_are_refused(prefix: str) -> None:
    with pytest.raises(BadInputError, match=r"zenoh\.prefix"):
        check_prefix(prefix)


@pytest.mark.parametrize("cell", ["", "cell/1", "*", "cell$1", "cell 1", "cell.1"])
def test_bad_cell_ids_are_refused(cell: str) -> None:
    with pytest.raises(BadInputError, match=r"daemon\.cell_id"):
        check_cell_id(cell)


def test_docs_are_generated_from_the_models() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert text == docgen.render(), "docs/api.md is stale: run python -m smartweldd.api.docgen"
    k = CellKeys("smartweld", "cell1")
    for key in [*(k.topic(t) for t in TOPICS), k.alive, *(k.cmd(n) for n in COMMANDS)]:
        assert f"`{key}`" in text
    for model in PAYLOADS:
        assert f"### {model.__name__}" in text and model.SCHEMA in text
    for code in ERROR_CODES:
        assert f"`{code}`" in text


def test_docgen_check_mode(tmp_path: Path) -> None:
    out = tmp_path / "api.md"
    assert docgen.main(["--check", "--out", str(out)]) == 1
    assert docgen.main(["--out", str(out)]) == 0
    assert docgen.main(["--check", "--out", str(out)]) == 0
