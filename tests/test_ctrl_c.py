"""Ctrl-C in the terminal during ``make run``'s cycle, as a new user does it: the terminal sends SIGINT to the
whole process group, the pipeline worker child included.

Before: a KeyboardInterrupt traceback from the cycle, and a second one from the spawned worker child, which
was still importing the pipeline when the signal came."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
import threading
import time
from pathlib import Path

from procs import children, gone

REPO = Path(__file__).resolve().parents[1]


async def test_ctrl_c_while_recording_stops_cleanly_with_one_line(tmp_path: Path) -> None:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "smartweldd.commands.demo_cycle", "--config", str(REPO / "config" / "sim.toml"),
        "--no-hmi", "--data-dir", str(tmp_path), cwd=REPO, start_new_session=True,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
        # as a terminal's foreground job has it: a suite started in the background by a non-interactive
        # shell (`make test &`, as some CI runners do) ignores SIGINT, and the cycle would inherit that
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert proc.stdout is not None and proc.stderr is not None
    try:
        async with asyncio.timeout(90):
            while b"state recording" not in (line := await proc.stdout.readline()):
                assert line, "the cycle ended before it recorded"
            kids = children(proc.pid)
            os.killpg(proc.pid, signal.SIGINT)  # what the terminal does on Ctrl-C
            out, err = await proc.communicate()
    finally:
        if proc.returncode is None:
            os.killpg(proc.pid, signal.SIGKILL)
            await proc.wait()
    text = err.decode()
    assert proc.returncode == 130, f"stderr:\n{text}\nstdout after 'state recording':\n{out.decode()}"
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert "interrupted" in text.strip().splitlines()[-1], text
    # the worker child is gone; multiprocessing's resource tracker, the other child, ends by itself when its
    # pipe closes at the parent's exit (measured 1-14 ms later): a bounded wait, not an orphan
    assert kids
    async with asyncio.timeout(5):
        while not all(gone(k) for k in kids):  # noqa: ASYNC110 - /proc offers nothing to await
            await asyncio.sleep(0.01)  # poll: /proc offers nothing to await
    # the recording was closed as a finished file, not left as a .part to recover
    names = [e.name for e in os.scandir(tmp_path) if ".mcap" in e.name]
    assert len(names) == 1 and names[0].endswith(".mcap"), names


def test_a_ctrl_c_during_a_worker_spawn_is_held_and_then_delivered_not_lost() -> None:
    """The pipeline worker is spawned with SIGINT held (the child must not die in its imports). Ignoring it in
    the parent instead lost a Ctrl-C that came during a spawn: the cycle ran on to the end and exited 0 (seen
    once in ``test_ctrl_c_while_recording_stops_cleanly_with_one_line``)."""
    from smartweldd.adapters import worker

    got: list[int] = []
    before = signal.signal(signal.SIGINT, lambda *_: got.append(1))
    try:
        with worker._sigint_held():
            # the terminal's Ctrl-C, in the middle of the spawn, aimed at this thread: a process-directed
            # os.kill goes to any thread that does not block it, and a suite run has other threads (the CI
            # run saw it delivered there, so never pending here); that path is not lost either, since Python
            # runs its handler in the main thread
            signal.pthread_kill(threading.get_ident(), signal.SIGINT)
            assert signal.SIGINT in signal.sigpending() and not got
        for _ in range(1000):  # the Python handler runs at the main thread's next bytecode boundaries
            if got:
                break
            time.sleep(0.001)
        assert got == [1]
        assert signal.SIGINT not in signal.sigpending()
    finally:
        signal.signal(signal.SIGINT, before)


def test_a_worker_child_is_shielded_from_ctrl_c_from_its_first_instruction() -> None:
    """From the spawn on, the child holds SIGINT (blocked) until ``_child_main`` ignores it: at no moment of
    its imports can the terminal's Ctrl-C kill it. (Spawning launches multiprocessing's resource tracker when
    it is not running, and that launch unblocked SIGINT: the child then started with it open.)"""
    from smartweldd.adapters import worker

    def shielded(pid: int) -> bool:
        status = dict(line.split(":\t", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines()
                      if ":\t" in line)
        return bool((int(status["SigBlk"], 16) | int(status["SigIgn"], 16)) & (1 << (signal.SIGINT - 1)))

    child = worker._Child("json")
    try:
        assert child.pid is not None
        seen = []
        for _ in range(20):  # through its start-up: blocked first, then ignored
            seen.append(shielded(child.pid))
            time.sleep(0.01)
        assert all(seen), seen
    finally:
        child.proc.kill()
        child.proc.join()
