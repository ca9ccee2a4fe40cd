"""Draw ``docs/state-machine.md`` from the transition table, so the docs cannot drift from the code.

``python -m smartweldd.cell.diagram [-o docs/state-machine.md]`` regenerates the file;
``tests/test_machine.py`` fails when the committed file differs from :func:`render`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from smartweldd.cell.machine import EVENTS, FROM_EVENT, TABLE, Branch, State, action_label


def _actions(b: Branch) -> str:
    return ", ".join(action_label(a) for a in b.actions)


def _label(ev_name: str, b: Branch) -> str:
    label = ev_name
    if b.when is not None:
        label += f" [{b.when.label}]"
    acts = _actions(b)
    if acts:
        label += f" / {acts}"
    return label


def _cell(state: State, b: Branch) -> str:
    target = state if b.target is None else b.target
    txt = f"→ {target.value}" if target is not state else "stay"
    if b.when is not None:
        txt = f"[{b.when.label}] {txt}"
    acts = _actions(b)
    if acts:
        txt += f" ({acts})"
    if b.sets:
        txt += " " + " ".join(f"{k}={v}" for k, v in b.sets.items())
    if b.fault is not None:
        txt += " fault=" + ("event reason" if b.fault == FROM_EVENT else b.fault)
    return txt


def render() -> str:
    out = [
        "# The cell state machine",
        "",
        "Generated from `smartweldd/cell/machine.py` by `python -m smartweldd.cell.diagram`; do not edit by",
        "hand (a test compares this file with the table). Every event that is not drawn is rejected in that",
        "state with the reason listed in the table below, and a rejected event changes nothing.",
        "",
        "The operator's flow (thesis 3.1): up button → lead-through; down → record; down → stop and process;",
        "up → lead-through off and home; then execute (confirmed on the HMI) → homing → ready again.",
        "",
        "```mermaid",
        "stateDiagram-v2",
        "    [*] --> idle",
    ]
    for (state, ev), rule in TABLE.items():
        if isinstance(rule, str):
            continue
        for b in rule:
            if b.reject is not None or b.target is None or b.target is state:
                continue
            out.append(f"    {state.value} --> {b.target.value}: {_label(ev.name, b)}")
    out += ["```", "", "## Every (state, event) pair", ""]
    out.append("| state | event | outcome |")
    out.append("|---|---|---|")
    for state in State:
        for ev in EVENTS:
            rule = TABLE[(state, ev)]
            if isinstance(rule, str):
                outcome = f"rejected: {rule}"
            else:
                parts = []
                for b in rule:
                    if b.reject is not None:
                        parts.append(f"[{b.when.label if b.when else ''}] rejected: {b.reject}")
                    else:
                        parts.append(_cell(state, b))
                outcome = "; otherwise ".join(parts)
            out.append(f"| {state.value} | {ev.name} | {outcome} |")
    out += ["", "Every accepted event also publishes the status (PublishStatus), and every state change sets",
            "the ASI light ring (SetLight) to the state's colour.", ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", default="docs/state-machine.md", help="file to write ('-' = stdout)")
    args = p.parse_args(argv)
    text = render()
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
