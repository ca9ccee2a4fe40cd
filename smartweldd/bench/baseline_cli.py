"""``python -m smartweldd.bench.baseline_cli DEMO.csv PATTERN.json OUT.json``: the thesis baseline as a command.

The same job as ``smartweldd process`` (read the recording and the pattern, write the move list as JSON) done by
the thesis's own algorithm (:mod:`smartweldd.bench.baseline`, no feasibility check), so that
``python -m smartweldd.bench.perf`` can time both as subprocesses in the same run, interpreter start included
(issue 10: ``smartweldd process`` must be no slower). Not a user command; exit 0 or 2 on a bad file.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from smartweldd.adapters.files import write_text_atomic
from smartweldd.adapters.recording_io import load_recording
from smartweldd.bench.baseline import thesis_movelist
from smartweldd.config import Config
from smartweldd.errors import SmartweldError


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 3:
        print("usage: python -m smartweldd.bench.baseline_cli DEMO.csv PATTERN.json OUT.json", file=sys.stderr)
        return 2
    demo, pattern, out = args
    try:
        rec = load_recording(demo)
        with open(pattern, encoding="utf-8") as f:
            workpieces = json.load(f)["workpieces"]
        ml = thesis_movelist(rec, workpieces, Config())
    except (SmartweldError, OSError, KeyError, ValueError) as exc:
        print(f"baseline: {exc}", file=sys.stderr)
        return 2
    write_text_atomic(Path(out), json.dumps(ml.to_dict(), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
