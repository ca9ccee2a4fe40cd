"""``smartweldd watch``: a terminal HMI over Zenoh - proof that any UI can drive the cell.

It shows the cell's status, a progress bar while executing and the move list, and sends commands on keys:
x execute (asks y/n first), a abort, h home, d discard, r reprocess, s status, m move list, q quit.
On a terminal the keys act at once and the screen redraws; with stdin not a terminal (a pipe, a script) it
reads one command per line (``execute`` / ``x``, ``y``, ``reprocess fit_tol_mm=0.5``, ``pattern FILE``...)
and prints one line per event, which makes it scriptable and testable.

Rendering (:func:`render`, :func:`event_line`) and key interpretation (:func:`interpret`) are pure; only
:func:`watch` touches Zenoh and the terminal.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import sys
import threading
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from pydantic import ValidationError

from smartweldd.adapters.zenoh_api import ApiError, ClientEvent, ZenohClient
from smartweldd.api.models import ErrorReply, LivePath, MoveListMsg, Progress, Reply, Status
from smartweldd.commands.arguments import watch_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.config import ZenohConfig, load_config
from smartweldd.errors import ConfigError

HELP = "keys: x execute  a abort  h home  d discard  r reprocess  s status  m move list  q quit"
KEY_COMMANDS = {"a": "abort", "h": "home", "d": "discard", "r": "reprocess", "s": "get_status",
                "m": "get_movelist"}
WORD_COMMANDS = {"abort": "abort", "home": "home", "discard": "discard", "reprocess": "reprocess",
                 "status": "get_status", "movelist": "get_movelist"}
STALE_AFTER_S = 3.5  # heartbeats are 1 s by default: three missed ones mean something is wrong
MAX_MOVE_ROWS = 16


@dataclass
class WatchState:
    """What the HMI knows; changed only by :func:`apply_event`, :func:`apply_answer` and :func:`interpret`."""

    cell_id: str
    prefix: str = "smartweld"
    alive: bool | None = None
    status: Status | None = None
    movelist: MoveListMsg | None = None
    progress: Progress | None = None
    path_demo: str | None = None
    path_points: int = 0
    path_last_mm: tuple[float, float, float] | None = None
    #: local time the last status arrived (staleness is judged on our clock, not the daemon's)
    status_received: datetime | None = None
    message: str = ""
    confirm_pending: bool = False
    log: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------------------------ pure

def progress_bar(fraction: float, width: int = 30) -> str:
    fraction = min(max(fraction, 0.0), 1.0)
    full = round(fraction * width)
    return "[" + "#" * full + "-" * (width - full) + f"] {fraction * 100:3.0f}%"


def _ago(stamp: datetime, now: datetime) -> float:
    return (now - stamp).total_seconds()


def render(state: WatchState, now: datetime | None = None) -> str:
    """The whole screen as text (no ANSI codes), from the state alone."""
    now = now or datetime.now(UTC)
    lines = []
    daemon = {None: "unknown", True: "running", False: "GONE"}[state.alive]
    lines.append(f"smartweld watch - {state.prefix}/{state.cell_id} - daemon {daemon}")
    st = state.status
    if st is None:
        lines.append("state: (no status yet)")
    else:
        silent_s = max(0.0, _ago(state.status_received or now, now))
        stale = f"  (STALE: no status for {silent_s:.0f} s)" if silent_s > STALE_AFTER_S else ""
        age = st.age_s + silent_s
        lines.append(f"state: {st.state.upper()} for {age:.1f} s   controller link: {st.controller_link}"
                     f"   demo: {st.demo_id or '-'}{stale}")
        if st.last_error is not None:
            lines.append(f"last error: [{st.last_error.code}] {st.last_error.reason}")
    prog = state.progress if st is not None and st.state == "executing" else None
    if prog is None and st is not None and st.progress is not None:
        prog = st.progress
    if prog is not None:
        lines.append(f"progress: {progress_bar(prog.fraction)}  move {prog.move}/{prog.moves}  "
                     f"workpiece {prog.workpiece}/{prog.workpieces}  {prog.kind} {prog.role}")
    if st is not None and st.state == "recording" and state.path_points:
        x, y, z = state.path_last_mm or (0.0, 0.0, 0.0)
        lines.append(f"path: {state.path_points} points, TCP at ({x:.1f}, {y:.1f}, {z:.1f}) mm")
    lines.append("")
    lines += render_movelist(state.movelist)
    lines.append("")
    if state.confirm_pending:
        lines.append(confirm_question(state))
    elif state.message:
        lines.append(f"> {state.message}")
    lines.append(HELP)
    return "\n".join(lines)


def render_movelist(msg: MoveListMsg | None, max_rows: int = MAX_MOVE_ROWS) -> list[str]:
    if msg is None:
        return ["move list: none"]
    ml = msg.movelist
    n_wp = len({m.workpiece for m in ml.moves})
    out = [f"move list of demo {msg.demo_id or '-'}: {len(ml.moves)} moves on {n_wp} workpiece(s), "
           f"{ml.speed_mm_s:.1f} mm/s, {ml.direction or 'open'}",
           "   #  kind   role      wp       x        y        z"]
    for i, m in enumerate(ml.moves[:max_rows]):
        x, y, z = m.target.pos_mm
        out.append(f"{i + 1:4d}  {m.kind:<5}  {m.role:<8}  {m.workpiece:2d}  {x:7.1f}  {y:7.1f}  {z:7.1f}")
    if len(ml.moves) > max_rows:
        out.append(f"   ... and {len(ml.moves) - max_rows} more")
    return out + review_lines(msg)


def review_lines(msg: MoveListMsg | None) -> list[str]:
    """The move list's confidence verdict, one line per entry (move numbers as in the table: 1-based)."""
    if msg is None or not msg.movelist.review:
        return []
    out = [f"REVIEW: the engine is not sure about {len(msg.movelist.review)} place(s); check before executing:"]
    for r in msg.movelist.review:
        out.append(f"  workpiece {r.workpiece} move #{r.move + 1}: {r.reason}")
    return out


def confirm_question(state: WatchState) -> str:
    if state.movelist is None:
        return "execute? (no move list received yet) [y/n]"
    ml = state.movelist.movelist
    # the review is shown again right above the question, so it is on screen when the operator answers
    head = "\n".join(review_lines(state.movelist))
    return ((head + "\n" if head else "") +
            f"execute {len(ml.moves)} moves of demo {state.movelist.demo_id or '-'} on "
            f"{len({m.workpiece for m in ml.moves})} workpiece(s)"
            f"{f' despite {len(ml.review)} review item(s)' if ml.review else ''}? [y/n]")


def event_line(event: ClientEvent) -> str | None:
    """One line for the line-mode log; None for events not worth a line (path samples)."""
    p = event.payload
    if event.topic == "alive":
        return f"[alive] {event.cell_id} {'up' if event.alive else 'gone'}"
    if isinstance(p, Status):
        err = f" last_error={p.last_error.code}" if p.last_error else ""
        return f"[status] {p.state} demo={p.demo_id or '-'} link={p.controller_link}{err}"
    if isinstance(p, Progress):
        return (f"[progress] move {p.move}/{p.moves} workpiece {p.workpiece}/{p.workpieces} {p.kind} "
                f"{progress_bar(p.fraction, 20)}")
    if isinstance(p, MoveListMsg):
        rv = f", REVIEW {len(p.movelist.review)}: " + "; ".join(r.reason for r in p.movelist.review) \
            if p.movelist.review else ""
        return f"[movelist] demo {p.demo_id or '-'}: {len(p.movelist.moves)} moves{rv}"
    return None


def apply_event(state: WatchState, event: ClientEvent, now: datetime | None = None) -> None:
    p = event.payload
    if event.topic == "alive":
        state.alive = event.alive
    elif isinstance(p, Status):
        if state.status is not None and p.stamp < state.status.stamp:
            return  # an older message overtaken by a newer one (replies and heartbeats interleave)
        if p.state != "executing":
            state.progress = None
        state.status = p
        state.status_received = now or datetime.now(UTC)
    elif isinstance(p, Progress):
        state.progress = p
    elif isinstance(p, MoveListMsg):
        state.movelist = p
    elif isinstance(p, LivePath):
        if p.demo_id != state.path_demo:
            state.path_demo, state.path_points = p.demo_id, 0
        state.path_points += len(p.points)
        state.path_last_mm = p.points[-1].pos_mm


def apply_answer(state: WatchState, answer: dict[str, Any], now: datetime | None = None) -> str:
    """Take a command's answer into the state; returns the line to show."""
    try:
        model = ErrorReply if answer.get("ok") is False else Reply
        parsed: Reply | ErrorReply = model.model_validate(answer)
    except ValueError as exc:
        state.message = f"unreadable answer: {str(exc).splitlines()[0]}"
        return state.message
    if isinstance(parsed, ErrorReply):
        state.message = f"{parsed.command} refused [{parsed.error.code}]: {parsed.error.reason}"
        return f"[error] {state.message}"
    if parsed.status is not None:
        apply_event(state, ClientEvent("status", state.cell_id, payload=parsed.status), now)
    if parsed.command == "get_movelist":
        state.movelist = parsed.movelist
    state.message = f"{parsed.command}: ok" + (f" - {parsed.message}" if parsed.message else "")
    return f"[reply] {state.message}"


Action = tuple[str, dict[str, Any]] | str | None


def interpret(state: WatchState, text: str) -> Action:
    """Turn a key or a line into ``(command, payload)``, ``"quit"``, ``("pattern", {"file": ...})`` or None
    (nothing to send; ``state.message`` says why). Handles the execute confirmation."""
    text = text.strip()
    word, _, rest = text.partition(" ")
    word = word.lower()
    if state.confirm_pending:
        state.confirm_pending = False
        if word in ("y", "yes"):
            return ("execute", {"confirm": True})
        state.message = "execute cancelled"
        return None
    if not word:
        return None
    if word in ("q", "quit", "exit"):
        return "quit"
    if word in ("x", "execute"):
        state.confirm_pending = True
        state.message = ""
        return None
    if word in ("?", "help"):
        state.message = HELP
        return None
    if word in ("p", "pattern"):
        if not rest.strip():
            state.message = "usage: pattern FILE.json"
            return None
        return ("pattern", {"file": rest.strip()})
    name = KEY_COMMANDS.get(word) or WORD_COMMANDS.get(word)
    if name is None:
        state.message = f"unknown key {text!r}; {HELP}"
        return None
    if name == "reprocess" and rest.strip():
        params: dict[str, float] = {}
        for item in rest.split():
            key, eq, value = item.partition("=")
            try:
                if not eq:
                    raise ValueError
                params[key] = float(value)
            except ValueError:
                state.message = f"reprocess parameters are key=number, got {item!r}"
                return None
        return ("reprocess", {"params": params})
    return (name, {})


# ---------------------------------------------------------------------------------------------- I/O

async def _stdin_lines() -> AsyncIterator[str]:
    """Lines from a non-terminal stdin, read on a daemon thread (a blocked read must not hold up exit)."""
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue[str | None] = asyncio.Queue()

    def reader() -> None:
        for line in sys.stdin:
            loop.call_soon_threadsafe(queue.put_nowait, line)
        loop.call_soon_threadsafe(queue.put_nowait, None)

    threading.Thread(target=reader, name="watch-stdin", daemon=True).start()
    while (line := await queue.get()) is not None:
        yield line


class _TtyKeys:
    """Single key presses from a terminal in cbreak mode. Entered before connecting, so keys typed during
    start-up are kept (TCSANOW: switching modes must not flush typed input); the mode is restored on exit."""

    def __enter__(self) -> _TtyKeys:
        import termios
        import tty

        self._fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd, termios.TCSANOW)
        return self

    def __exit__(self, *exc: object) -> None:
        import termios

        termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)

    async def keys(self) -> AsyncIterator[str]:
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue[str] = asyncio.Queue()
        fd = self._fd
        loop.add_reader(fd, lambda: queue.put_nowait(os.read(fd, 64).decode("utf-8", "replace")))
        try:
            while True:
                chunk = await queue.get()
                if not chunk or "\x04" in chunk:  # EOF / Ctrl-D
                    return
                for ch in chunk:
                    yield ch
        finally:
            loop.remove_reader(fd)


async def watch(client: ZenohClient, keys: AsyncIterator[str], out: TextIO, *, screen: bool,
                cell_id: str, prefix: str = "smartweld", refresh_s: float = 1.0) -> WatchState:
    """Run the HMI until ``q`` or the end of ``keys``. ``screen`` redraws the full screen (terminal);
    otherwise one line per event is printed. Returns the final state (for tests)."""
    state = WatchState(cell_id=cell_id, prefix=prefix)

    def show(line: str | None = None) -> None:
        if screen:
            out.write("\x1b[H\x1b[2J" + render(state) + "\n")
        elif line:
            out.write(line + "\n")
        out.flush()

    async def send(name: str, payload: dict[str, Any]) -> None:
        try:
            answer = await client.command(name, payload)
        except ApiError as exc:
            state.message = str(exc)
            show(f"[error] {exc}")
            return
        show(apply_answer(state, answer))

    async def events() -> None:
        last_status_line = None
        while True:
            ev = await client.events.get()
            apply_event(state, ev)
            line = event_line(ev)
            if ev.topic == "status":  # the heartbeat repeats the status every second: log changes only
                if line == last_status_line:
                    line = None
                else:
                    last_status_line = line
            show(line)

    async def ticker() -> None:  # keeps "for N s" and staleness current on the screen
        while True:
            await asyncio.sleep(refresh_s)
            show()

    async def keyloop() -> None:
        async for text in keys:
            action = interpret(state, text)
            if action == "quit":
                return
            if isinstance(action, tuple) and action[0] == "pattern":
                try:
                    raw = await asyncio.to_thread(Path(action[1]["file"]).read_text, encoding="utf-8")
                    body = json.loads(raw)
                except (OSError, json.JSONDecodeError) as exc:
                    state.message = f"cannot read pattern {action[1]['file']}: {exc}"
                    show(f"[error] {state.message}")
                    continue
                await send("set_pattern", body)
            elif isinstance(action, tuple):
                await send(*action)
                if not screen and action[0] in ("get_status", "get_movelist"):
                    out.write(render(state) + "\n")  # line mode: the full picture on request
            else:
                show(confirm_question(state) if state.confirm_pending else
                     (f"> {state.message}" if state.message else None))

    tasks = [asyncio.create_task(events(), name="watch-events")]
    if screen:
        tasks.append(asyncio.create_task(ticker(), name="watch-ticker"))
    try:
        show()
        # a late-joining HMI asks instead of waiting for the heartbeat / the next move list
        for name in ("get_status", "get_movelist"):
            with contextlib.suppress(ApiError):
                apply_answer(state, await client.command(name, timeout_s=client.timeout_s))
        show(f"[status] {state.status.state}" if state.status is not None else "[status] no answer yet")
        await keyloop()
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    return state


# ---------------------------------------------------------------------------------------------- CLI

def client_config(args: argparse.Namespace) -> ZenohConfig:
    """The client's [zenoh] section: the profile given with --config (or the defaults) with the command line's
    login options over it. BadInputError/ConfigError name what is wrong (exit 2)."""
    base = load_config(args.config).zenoh if getattr(args, "config", None) else ZenohConfig(mode="client")
    tls = base.tls.model_dump()
    for opt, key in (("ca", "root_ca_certificate"), ("cert", "certificate"), ("key", "private_key")):
        if getattr(args, opt, None):
            tls[key] = getattr(args, opt)
    if getattr(args, "cert", None):
        tls["enable_mtls"] = True
    auth = base.auth.model_dump()
    if getattr(args, "user", None):
        auth["user"] = args.user
    if getattr(args, "password_file", None):
        auth.update(password_file=args.password_file, password=None)
    update: dict[str, Any] = {"mode": "client", "prefix": args.prefix}
    if args.connect:
        update["connect"] = list(args.connect)
    try:
        return ZenohConfig.model_validate({**base.model_dump(), **update, "tls": tls, "auth": auth})
    except ValidationError as exc:
        err = exc.errors()[0]
        raise ConfigError(f"login options: {err['msg']}", key="zenoh." + ".".join(str(x) for x in err["loc"])) \
            from exc


def run(args: argparse.Namespace, *, stdin_is_tty: Callable[[], bool] | None = None) -> int:
    zcfg = client_config(args)
    connect = list(zcfg.connect) or ["tcp/127.0.0.1:7447"]
    is_tty = (stdin_is_tty or (lambda: sys.stdin.isatty() and sys.stdout.isatty()))()

    async def main(keys: AsyncIterator[str]) -> int:
        async with ZenohClient.from_config(zcfg, connect=connect, cell_id=args.cell,
                                           timeout_s=args.timeout) as c:
            await watch(c, keys, sys.stdout, screen=is_tty, cell_id=args.cell, prefix=args.prefix)
        return 0

    if not is_tty:
        return asyncio.run(main(_stdin_lines()))
    with _TtyKeys() as tty_keys:
        return asyncio.run(main(tty_keys.keys()))
