"""Read a workpiece pattern file (JSON, ``{"workpieces": [{"x_mm", "y_mm", "rz_deg"}, ...]}``).

The validation itself is pure (:meth:`smartweldd.pipeline.pattern.Pattern.from_dict`); this adapter only reads
the file and turns read/JSON failures into a PatternError naming the file and line.
"""

from __future__ import annotations

import json
from pathlib import Path

from smartweldd.errors import PatternError
from smartweldd.pipeline.pattern import Pattern


def load_pattern(path: str | Path | None) -> Pattern:
    """The pattern in ``path``; None gives the default (one workpiece, the demonstrated one, at identity)."""
    if path is None:
        return Pattern.single()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise PatternError(f"cannot read pattern: {exc.strerror}", path=str(p)) from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PatternError(f"not valid JSON: {exc.msg}", path=str(p), line=exc.lineno) from exc
    return Pattern.from_dict(data, source=str(p))
