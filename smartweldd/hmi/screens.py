"""``python -m smartweldd.hmi.screens --out docs/hmi`` (``make hmi-screens``): every screen of the HMI, as a
10" panel (1280 x 800) shows it, taken from a real run against the simulated cell; and the state latency.

The run: a pattern with a workpiece off the table makes processing fail (the fault screen, with the exit
reason); the cell restarts (same Zenoh port: the page reconnects by itself) and the scripted operator
demonstrates the rounded rectangle of ``config/sim.toml`` on three workpieces; the program, the confirmation,
the execution, the pattern editor and the reprocess form with the daemon's errors, the history, and the daemon
lost. It rewrites the latency lines between the ``<!-- latency -->`` markers of ``docs/hmi.md``.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from smartweldd.hmi.devcell import (
    REPO,
    Browser,
    HmiProcess,
    SimCellThread,
    chromium_missing,
    click,
    page_js,
    press,
    sim_cell_config,
    wait_homed_ready,
    wait_page,
    wait_seen,
    wait_state,
)

DOC = REPO / "docs" / "hmi.md"


def _tab(page: Any, name: str) -> None:
    page.find_element("css selector", f"nav [data-tab={name}]").click()


def _type(page: Any, element_id: str, value: str) -> None:
    el = page.find_element("id", element_id)
    el.clear()
    el.send_keys(value)


def _editor_screens(page: Any, shot: Callable[[str], None]) -> None:
    """The pattern editor and the reprocess form with the daemon's errors, then the history."""
    _tab(page, "pattern")
    _type(page, "wp-2-y_mm", "900")
    click(page, "btn-set_pattern")
    wait_page(page, "document.getElementById('err-wp-2-y_mm').textContent.length > 0", 10)
    shot("09-pattern-error")
    _tab(page, "reprocess")
    _type(page, "param-fit_tol_mm", "-1")
    click(page, "btn-reprocess")
    wait_page(page, "document.getElementById('err-param-fit_tol_mm').textContent.length > 0", 10)
    shot("10-reprocess-error")
    _tab(page, "history")
    wait_page(page, "document.querySelectorAll('#history li .show').length > 0", 15)
    page.find_elements("css selector", "#history li .show")[0].click()
    wait_page(page, "document.getElementById('history-summary').textContent.includes('moves')", 30)
    wait_page(page, "[...document.querySelectorAll('#history-plots img')].every(i => i.complete)", 15)
    shot("11-history")


def take(out: Path) -> list[float]:
    """Take every screenshot into ``out``; returns the page's publish-to-paint latencies (ms)."""
    out.mkdir(parents=True, exist_ok=True)
    data = Path(tempfile.mkdtemp(prefix="smartweldd-screens-"))
    # the fault on the short open seam (an infeasible pattern is searched long before it is refused), the
    # cycle on the rounded rectangle of config/sim.toml (lines and arcs)
    cfg = sim_cell_config(data, family="rounded_rect", seed=1, speed_factor=15.0)
    cell = SimCellThread(sim_cell_config(data, family="open", seed=1, speed_factor=15.0)).start()
    hmi = HmiProcess(cfg, cell.endpoint).start()
    browser = Browser()
    page = browser.driver

    def shot(name: str) -> None:
        page.save_screenshot(str(out / f"{name}.png"))

    try:
        page.get(hmi.url)
        wait_state(page, "idle", 30)
        wait_page(page, "hmi.status.controller_link === 'up'", 10)
        shot("01-idle")

        # a fault with its exit reason: workpiece 2 far beyond the table, set before any demonstration
        _tab(page, "pattern")
        _type(page, "wp-1-x_mm", "800")
        click(page, "btn-set_pattern")
        wait_page(page, "document.getElementById('ok-set_pattern').textContent.length > 0", 10)
        _tab(page, "program")
        cell.start_scenario()
        wait_state(page, "fault", 240)
        shot("02-fault")

        # the cell restarts: the open page shows the daemon lost, then reconnects by itself
        cell.stop()
        wait_page(page, "document.getElementById('state').dataset.state === 'lost'", 15)
        shot("03-daemon-lost")
        cell = SimCellThread(cfg, zenoh_port=cell.zenoh_port).start()
        wait_state(page, "idle", 40)
        wait_page(page, "hmi.status.controller_link === 'up'", 10)
        page.refresh()  # the pattern editor back to the config's pattern (the new daemon has it)
        wait_state(page, "idle", 30)
        cell.start_scenario()
        wait_seen(page, "recording", 30)
        wait_page(page, "hmi.path.length > 40 || hmi.status.state !== 'recording'", 30)
        shot("04-recording")
        wait_homed_ready(page, 90)
        time.sleep(0.3)
        shot("05-program")
        press(page, "btn-execute")
        wait_page(page, "!document.getElementById('confirm').hidden", 5)
        shot("06-confirm")
        click(page, "btn-confirm-yes")
        wait_state(page, "executing", 15)
        wait_page(page, "hmi.progress && hmi.progress.workpiece >= 2", 90)
        shot("07-executing")
        wait_page(
            page, "hmi.status.state === 'ready' && document.getElementById('progress').dataset.pct === '100'", 120)
        shot("08-done")

        _editor_screens(page, shot)
        transitions = page_js(page, "hmi.stats.transitions")
        print("state latencies, daemon stamp -> HMI -> page DOM -> painted (ms):", ", ".join(
            f"{t['state']} {t['hmi_rx_ms'] - t['stamp_ms']:.0f}+{t['shown_ms'] - t['hmi_rx_ms']:.0f}"
            f"+{t.get('painted_ms', float('nan')) - t['shown_ms']:.0f}" for t in transitions[1:]))
        # the DOM time: while Chromium takes a screenshot its next frame waits for the capture
        return [t["shown_ms"] - t["stamp_ms"] for t in transitions[1:]]
    finally:
        browser.close()
        hmi.stop()
        cell.stop()


def latency_lines(lat: list[float]) -> str:
    import os

    load = os.getloadavg()[0]
    return (f"State shown on the page after the daemon published it (daemon `stamp` to the page's DOM showing"
            f" it, same machine clock), over the {len(lat)} state changes of this run: median "
            f"**{statistics.median(lat):.0f} ms**, max {max(lat):.0f} ms (load average {load:.1f} on 2 cores; "
            f"`make hmi-screens`, {time.strftime('%Y-%m-%d')}).")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m smartweldd.hmi.screens", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "docs" / "hmi"), help="folder of the PNGs")
    parser.add_argument("--no-doc", action="store_true", help="do not rewrite the latency lines of docs/hmi.md")
    args = parser.parse_args(argv)
    why = chromium_missing()
    if why:
        print(f"hmi screens: {why}", file=sys.stderr)
        return 2
    lat = take(Path(args.out))
    line = latency_lines(lat)
    print(line)
    if not args.no_doc and DOC.exists():
        text = DOC.read_text(encoding="utf-8")
        new = re.sub(r"(<!-- latency -->\n).*?(\n<!-- /latency -->)", lambda m: m.group(1) + line + m.group(2),
                     text, flags=re.S)
        DOC.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
