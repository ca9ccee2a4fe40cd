"""``smartweldd --help`` and argument errors import none of the heavy libraries (issue 10).

Checked in a fresh interpreter, since this test process has imported everything already. Not a timed test: the
wall time (<= 150 ms) is measured by ``python -m smartweldd.bench.perf`` and reported in docs/performance.md.
"""

import json
import subprocess
import sys

import pytest

HEAVY = ("numpy", "scipy", "zenoh", "mcap", "pydantic", "matplotlib", "structlog")

PROBE = """
import contextlib, io, json, sys
from smartweldd.cli import main
err = io.StringIO()
code = None
with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
    try:
        main(sys.argv[1:])
    except SystemExit as exc:
        code = exc.code
heavy = sorted({m.split(".")[0] for m in sys.modules} & set(json.loads(HEAVY)))
print(json.dumps({"code": code, "heavy": heavy, "err": err.getvalue()}))
"""


def _probe(*argv: str) -> dict[str, object]:
    code = f"HEAVY = {json.dumps(json.dumps(HEAVY))}\n" + PROBE
    p = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, check=True,
                       timeout=60)
    return json.loads(p.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


@pytest.mark.parametrize("argv", [
    ["--help"],
    ["process", "--help"],
    ["watch", "--help"],
    ["bench", "--help"],
])
def test_help_imports_nothing_heavy(argv: list[str]) -> None:
    out = _probe(*argv)
    assert out["code"] == 0
    assert out["heavy"] == []


@pytest.mark.parametrize(("argv", "says"), [
    (["process"], "the following arguments are required"),
    (["replay", "x.mcap", "--rate", "fast"], "invalid float value"),
    (["weld-everything"], "invalid choice"),
    ([], "the following arguments are required"),
])
def test_argument_errors_import_nothing_heavy(argv: list[str], says: str) -> None:
    out = _probe(*argv)
    assert out["code"] == 2
    assert says in str(out["err"])
    assert out["heavy"] == []
