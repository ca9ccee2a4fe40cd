"""The HMI page in a real headless Chromium, against the simulated cell: real TCP to the sim controller, the
real daemon on loopback Zenoh, ``smartweldd hmi`` as a separate process, the page driven by clicks.

The tests share one cell and one browser (module fixtures) and run in file order, as an operator's shift
would: a whole cycle by clicking, an abort during execution, bad input, then the daemon and the HMI process
restarting under the open page. Each test reaches the state it needs from wherever the previous one left it.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from smartweldd.hmi.devcell import (
    Browser,
    HmiProcess,
    SimCellThread,
    chromium_missing,
    click,
    enabled,
    page_js,
    press,
    sim_cell_config,
    text,
    wait_homed_ready,
    wait_page,
    wait_seen,
    wait_state,
)
from smartweldd.protocol.constants import ExecStatus

pytestmark = pytest.mark.skipif(chromium_missing() is not None, reason=str(chromium_missing()))


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimCellThread]:
    cfg = sim_cell_config(tmp_path_factory.mktemp("hmi-data"), speed_factor=30.0)
    c = SimCellThread(cfg).start()
    yield c
    c.stop()


@pytest.fixture(scope="module")
def hmi(cell: SimCellThread) -> Iterator[HmiProcess]:
    # stale after 1.5 s of silence (the heartbeat is 1 s), so the freeze test is short
    h = HmiProcess(cell.cfg, cell.endpoint, env={"SMARTWELDD__HMI__STALE_AFTER_S": "1.5"}).start()
    yield h
    h.stop()


@pytest.fixture(scope="module")
def page(hmi: HmiProcess) -> Iterator[object]:
    b = Browser()
    b.driver.get(hmi.url)
    yield b.driver
    b.close()


def daemon_movelist(cell: SimCellThread):  # type: ignore[no-untyped-def]
    return cell.call(lambda: cell.daemon.demo.movelist)


def ensure_ready(cell: SimCellThread, page) -> None:  # type: ignore[no-untyped-def]
    """A program waiting in ready, made by the scripted operator if there is none yet."""
    wait_page(page, "hmi.wsState === 'up' && hmi.daemon === 'up' && hmi.status", 20)
    if page_js(page, "hmi.status.state") == "ready" and page_js(page, "!!hmi.program"):
        return
    wait_state(page, "idle", 20)
    wait_page(page, "hmi.status.controller_link === 'up'", 10)
    cell.start_scenario()
    wait_homed_ready(page)


def coloured_pixels_js(rgb: tuple[int, int, int], more_than: int) -> str:
    """A page expression: more than ``more_than`` canvas pixels are (nearly) this colour (something was drawn
    in it)."""
    r, g, b = rgb
    return (f"""(() => {{
        const c = document.getElementById('canvas'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0; for (let i = 0; i < d.length; i += 4)
          if (Math.abs(d[i] - {r}) < 40 && Math.abs(d[i + 1] - {g}) < 40 && Math.abs(d[i + 2] - {b}) < 40) n++;
        return n > {more_than}; }})()""")


def test_a_whole_cycle_by_clicking_the_page(cell: SimCellThread, page) -> None:  # type: ignore[no-untyped-def]
    wait_state(page, "idle", 20)
    assert enabled(page, "btn-abort") and not enabled(page, "btn-execute") and not enabled(page, "btn-discard")
    assert "no move list" in page.find_element("id", "btn-execute").get_attribute("title")
    wait_page(page, "hmi.status.controller_link === 'up'", 10)
    cell.start_scenario()  # the scripted operator: lead-through on, record, stop, lead-through off
    wait_seen(page, "recording", 20)
    wait_page(page, "hmi.path.length > 3", 10, "live TCP path")
    wait_homed_ready(page)

    ml = daemon_movelist(cell)
    assert page_js(page, "hmi.program.moves.length") == len(ml.moves)
    assert page_js(page, "hmi.program.workpieces") == len(ml.workpieces) == 3
    assert page_js(page, "hmi.program.marks.length") == 3
    assert text(page, "p-speed") == f"{ml.speed_mm_s:.1f} mm/s"
    assert "°" in text(page, "p-j6")
    # the MoveL welds and the MoveJ transfers, drawn in their colours (on the next frame)
    wait_page(page, coloured_pixels_js((0x00, 0x40, 0xFF), 100), 5, "MoveL drawn")
    wait_page(page, coloured_pixels_js((0xE0, 0x00, 0x00), 20), 5, "MoveJ drawn")

    # Execute asks first, naming the workpieces and the speed; Cancel sends nothing
    press(page, "btn-execute")
    wait_page(page, "!document.getElementById('confirm').hidden", 5)
    assert text(page, "confirm-text").startswith(f"Weld 3 workpieces at {ml.speed_mm_s:.1f} mm/s")
    click(page, "btn-confirm-no")
    assert page_js(page, "hmi.status.state") == "ready"
    press(page, "btn-execute")
    click(page, "btn-confirm-yes")
    wait_state(page, "executing", 10)
    assert not enabled(page, "btn-home") and not enabled(page, "btn-discard") and enabled(page, "btn-abort")
    wait_page(page, "hmi.progress && hmi.progress.move > 1", 20, "progress")
    # execution done -> homing -> ready; every workpiece's bar full
    wait_state(page, "ready", 60)
    wait_page(page, "document.getElementById('progress').dataset.pct === '100'", 5, "100 %")
    bars = page_js(page, "[...document.querySelectorAll('#bars .bar')].map(b => b.dataset.pct)")
    assert bars == ["100", "100", "100"]
    runs = cell.call(lambda: list(cell.sim.log.exec_done))
    assert runs[-1].status == ExecStatus.OK and runs[-1].n_done == len(ml.moves)

    n = len(page_js(page, "hmi.stats.transitions"))
    press(page, "btn-home")
    wait_page(page, f"hmi.stats.transitions.slice({n}).map(t => t.state).join() === 'homing,ready'", 30)

    # from the browser: the daemon's publish stamp of each new state to the frame that showed it
    lat = [t["painted_ms"] - t["stamp_ms"] for t in page_js(page, "hmi.stats.transitions")[1:] if "painted_ms" in t]
    assert len(lat) >= 8, lat
    print(f"\nstate shown after publish: median {statistics.median(lat):.0f} ms, max {max(lat):.0f} ms, n {len(lat)}")
    assert statistics.median(lat) < 200  # the bound, on the median (2 cores shared: no tail bound)


def test_abort_during_execution_stops_the_motion(cell: SimCellThread, page) -> None:  # type: ignore[no-untyped-def]
    ensure_ready(cell, page)
    runs_before = len(cell.call(lambda: cell.sim.log.exec_done))
    press(page, "btn-execute")
    click(page, "btn-confirm-yes")
    wait_state(page, "executing", 10)
    wait_page(page, "hmi.progress && hmi.progress.move >= 2", 20)

    # a command that does not apply (as from a page that lagged behind the cell; the button itself is disabled
    # now): the page's own command path, the daemon refuses it, the reason shows beside Home, the run goes on
    assert not enabled(page, "btn-home")
    page.execute_script("command('home', {});")
    wait_page(page, "document.getElementById('err-home').textContent.length > 0", 5)
    assert "executing; abort first" in text(page, "err-home")
    assert cell.call(lambda: cell.sim.executing)

    click(page, "btn-abort")
    wait_state(page, "ready", 10)  # the table: executing + abort -> ready, the move list kept
    # the controller's EXEC_DONE(aborted) follows the daemon's state change by a few ms
    deadline = time.monotonic() + 5.0
    while len(runs := cell.call(lambda: list(cell.sim.log.exec_done))) == runs_before and time.monotonic() < deadline:
        time.sleep(0.05)  # poll: the sim in another thread, read through cell.call
    assert len(runs) == runs_before + 1 and runs[-1].status == ExecStatus.ABORTED
    assert runs[-1].n_done < len(daemon_movelist(cell).moves)
    assert not cell.call(lambda: cell.sim.executing)
    assert text(page, "err-abort") == ""


def test_bad_input_shows_the_daemons_error_beside_the_field(cell: SimCellThread, page) -> None:  # type: ignore[no-untyped-def]
    ensure_ready(cell, page)
    demo = page_js(page, "hmi.program.demo_id")
    n_reprocess = cell.call(lambda: cell.daemon.demo.reprocesses)

    # a pipeline parameter out of range: the daemon names it, the page shows it under that input
    page.find_element("css selector", "nav [data-tab=reprocess]").click()
    field = page.find_element("id", "param-fit_tol_mm")
    field.clear()
    field.send_keys("-1")
    click(page, "btn-reprocess")
    wait_page(page, "document.getElementById('err-param-fit_tol_mm').textContent.length > 0", 5)
    assert "greater than 0" in text(page, "err-param-fit_tol_mm")
    assert "bad" in field.get_attribute("class")
    assert text(page, "err-reprocess") == ""
    # a value that is not a number never leaves the page
    field.clear()
    field.send_keys("abc")
    click(page, "btn-reprocess")
    assert "not a number" in text(page, "err-param-fit_tol_mm")
    field.clear()
    field.send_keys("0.35")

    # a pattern entry that is not a number: refused beside its cell, nothing sent
    page.find_element("css selector", "nav [data-tab=pattern]").click()
    cell_input = page.find_element("id", "wp-1-y_mm")
    cell_input.clear()
    cell_input.send_keys("12x")
    click(page, "btn-set_pattern")
    assert "not a number" in text(page, "err-wp-1-y_mm")

    # a workpiece off the table: the daemon refuses the pattern, naming the field; the page shows it there
    cell_input.clear()
    cell_input.send_keys("5000")
    click(page, "btn-set_pattern")
    wait_page(page, "document.getElementById('err-wp-1-y_mm').textContent.includes('off the table')", 5)
    assert "workpiece 2" in text(page, "err-wp-1-y_mm")
    assert "bad" in cell_input.get_attribute("class") and text(page, "err-set_pattern") == ""
    assert cell.call(lambda: len(cell.daemon.runner.pattern.workpieces)) == 3
    assert cell.call(lambda: cell.daemon.runner.pattern.workpieces[1].y_mm) == 200.0

    # nothing changed: same state, same move list, no reprocessing
    assert page_js(page, "hmi.status.state") == "ready" and page_js(page, "hmi.program.demo_id") == demo
    assert cell.call(lambda: cell.daemon.machine.state.value) == "ready"
    assert cell.call(lambda: cell.daemon.demo.reprocesses) == n_reprocess
    page.find_element("css selector", "nav [data-tab=program]").click()


def test_the_page_shows_a_frozen_daemon_as_stale(cell: SimCellThread, page) -> None:  # type: ignore[no-untyped-def]
    wait_page(page, "hmi.daemon === 'up'", 20)
    state = page_js(page, "hmi.status.state")
    cell.run(_freeze(3.0), timeout_s=10)  # the daemon's event loop blocked: no heartbeat, token still there
    wait_page(page, "hmi.daemon === 'up' && hmi.status", 20)
    assert page_js(page, "hmi.stats.daemon_states").count("stale") >= 1
    assert page_js(page, "hmi.status.state") == state


async def _freeze(seconds: float) -> None:
    import time

    time.sleep(seconds)  # noqa: ASYNC251 - deliberately blocking the daemon's loop: the hang being simulated


def test_the_page_reconnects_after_a_daemon_restart(cell: SimCellThread, page) -> None:  # type: ignore[no-untyped-def]
    wait_page(page, "hmi.daemon === 'up'", 20)
    connects = page_js(page, "hmi.stats.connects")
    cell.stop()
    wait_page(page, "document.getElementById('state').dataset.state === 'lost'", 10, "daemon lost shown")
    assert not enabled(page, "btn-execute") and enabled(page, "btn-abort")
    cell.start()
    wait_state(page, "idle", 30)  # a fresh daemon: idle, no move list
    wait_page(page, "!hmi.program", 5)
    assert page_js(page, "hmi.stats.connects") == connects  # the page itself never reloaded or reconnected
    click(page, "btn-abort")  # and the new daemon answers it
    wait_page(page, "hmi.pending.size === 0", 5)
    assert text(page, "err-abort") == ""


def test_the_page_reconnects_after_an_hmi_restart(cell: SimCellThread, hmi: HmiProcess, page) -> None:  # type: ignore[no-untyped-def]
    wait_page(page, "hmi.daemon === 'up'", 20)
    connects = page_js(page, "hmi.stats.connects")
    hmi.stop()
    wait_page(page, "hmi.wsState === 'down'", 10)
    assert text(page, "state-name").lower() == "hmi offline"
    hmi.start()
    wait_page(page, f"hmi.stats.connects > {connects}", 15, "the page reconnected")
    wait_state(page, page_js(page, "hmi.status.state"), 15)
    click(page, "btn-abort")
    wait_page(page, "hmi.pending.size === 0", 5)
    assert text(page, "err-abort") == ""


def test_history_lists_the_demonstrations_with_summary_and_download(cell: SimCellThread, hmi: HmiProcess, page) -> None:  # type: ignore[no-untyped-def]
    page.find_element("css selector", "nav [data-tab=history]").click()
    wait_page(page, "document.querySelectorAll('#history li').length > 0", 10)
    mcaps = sorted(Path(cell.cfg.daemon.data_dir).glob("*.mcap"))
    assert page_js(page, "document.querySelectorAll('#history li').length") == len(mcaps)
    page.find_element("css selector", "#history li .show").click()
    wait_page(page, "document.getElementById('history-summary').textContent.includes('moves')", 15)
    href = page.find_element("css selector", "#history li a.dl").get_attribute("href")
    import urllib.request

    with urllib.request.urlopen(href, timeout=10) as r:
        body = r.read()
        assert r.headers["Content-Disposition"].startswith("attachment")
    assert body[:8] == b"\x89MCAP0\r\n" and any(body == p.read_bytes() for p in mcaps)
    page.find_element("css selector", "nav [data-tab=program]").click()
