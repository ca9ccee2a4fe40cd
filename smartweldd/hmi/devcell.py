"""A simulated cell, the HMI process and a headless Chromium, for the browser tests and the screenshots.

Not used by the HMI itself. :class:`SimCellThread` runs :func:`smartweldd.commands.demo_cycle.sim_cell` (the
simulated controller on real TCP and the real daemon, a Zenoh router on loopback) on an event loop of its own
thread, so a blocking WebDriver can click the page meanwhile; it can be stopped and started again on the same
Zenoh port (a daemon restart). :class:`HmiProcess` is ``smartweldd hmi`` as the operator starts it, a separate
process. :func:`chromium` is the system Chromium through chromedriver (Debian ``chromium``,
``chromium-driver``), with the flags a root sandbox needs.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Coroutine
from pathlib import Path
from typing import Any, TypeVar

from smartweldd.commands.demo_cycle import free_port, sim_cell
from smartweldd.config import Config, load_config
from smartweldd.sim.controller import SimController

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
T = TypeVar("T")


def chromium_missing() -> str | None:
    """Why the browser tests cannot run here, or None."""
    for exe in (CHROMIUM, CHROMEDRIVER):
        if not os.access(exe, os.X_OK):
            return f"{exe} is not installed (Debian packages chromium, chromium-driver; .ci/run installs them)"
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[dev]')"
    return None


def sim_cell_config(data_dir: Path, *, family: str = "open", seed: int = 1, pattern: bool = True,
                    speed_factor: float = 15.0) -> Config:
    """config/sim.toml without auto-confirmation (the operator clicks Execute), data in ``data_dir``."""
    cfg = load_config(REPO / "config" / "sim.toml", environ={})
    return cfg.model_copy(update={
        # these runs are about the page, not link liveness: a loaded machine (2 cores, many test processes)
        # must not fault the sim link by a 1 s scheduling stall
        "link": cfg.link.model_copy(update={"heartbeat_s": 0.5, "peer_timeout_s": 5.0, "command_timeout_s": 10.0}),
        "sim": cfg.sim.model_copy(update={"family": family, "seed": seed, "speed_factor": speed_factor}),
        "daemon": cfg.daemon.model_copy(update={
            "data_dir": str(data_dir), "auto_confirm": False, "write_plots": True,
            "pattern_file": str(REPO / "config" / "pattern-sim.json") if pattern else None})})


class SimCellThread:
    """The simulated cell on its own event loop thread. ``start()`` / ``stop()`` may repeat (same Zenoh port)."""

    def __init__(self, cfg: Config, *, zenoh_port: int | None = None) -> None:
        self.cfg = cfg
        self.zenoh_port = zenoh_port or free_port()
        self.sim: SimController | None = None
        self.daemon: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.zenoh_port}"

    def start(self, timeout_s: float = 20.0) -> SimCellThread:
        ready = threading.Event()
        self._error = None

        async def main() -> None:
            self._loop = asyncio.get_running_loop()
            self._stop = asyncio.Event()
            try:
                async with sim_cell(self.cfg, data_dir=self.cfg.daemon.data_dir, zenoh_port=self.zenoh_port,
                                    autostart=False) as (sim, daemon):
                    self.sim, self.daemon = sim, daemon
                    ready.set()
                    await self._stop.wait()
            except BaseException as exc:
                self._error = exc
                raise
            finally:
                ready.set()

        self._thread = threading.Thread(target=lambda: asyncio.run(main()), name="sim-cell", daemon=True)
        self._thread.start()
        if not ready.wait(timeout_s) or self._error is not None:
            raise RuntimeError(f"the simulated cell did not start: {self._error!r}")
        return self

    def call(self, fn: Callable[[], T], timeout_s: float = 10.0) -> T:
        """Run ``fn`` on the cell's loop (the sim and the daemon are not thread-safe) and return its result."""
        assert self._loop is not None
        fut: concurrent.futures.Future[T] = concurrent.futures.Future()

        def run() -> None:
            try:
                fut.set_result(fn())
            except BaseException as exc:
                fut.set_exception(exc)

        self._loop.call_soon_threadsafe(run)
        return fut.result(timeout_s)

    def run(self, coro: Coroutine[Any, Any, T], timeout_s: float = 30.0) -> T:
        assert self._loop is not None
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result(timeout_s)

    def start_scenario(self) -> None:
        self.call(lambda: self.sim.start_scenario())  # type: ignore[union-attr]

    def stop(self, timeout_s: float = 20.0) -> None:
        if self._thread is None:
            return
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout_s)
        self._thread, self._loop = None, None


class HmiProcess:
    """``python -m smartweldd hmi`` on a free port, connected to ``endpoint``; ``start()`` / ``stop()``."""

    def __init__(self, cfg: Config, endpoint: str, *, port: int | None = None,
                 env: dict[str, str] | None = None, config_path: str | Path | None = None) -> None:
        self.cfg = cfg
        self.config_path = str(config_path or REPO / "config" / "sim.toml")
        self.extra_env = dict(env or {})
        self.endpoint = endpoint
        self.port = port or free_port()
        self.proc: subprocess.Popen[str] | None = None
        self.output: list[str] = []

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def start(self, timeout_s: float = 30.0) -> HmiProcess:
        env = dict(os.environ)
        env.update({
            "SMARTWELDD__HMI__CONNECT": f'["{self.endpoint}"]', "SMARTWELDD__HMI__PORT": str(self.port),
            "SMARTWELDD__DAEMON__CELL_ID": f'"{self.cfg.daemon.cell_id}"',
            "SMARTWELDD__DAEMON__DATA_DIR": f'"{self.cfg.daemon.data_dir}"',
            "SMARTWELDD__DAEMON__PATTERN_FILE": f'"{self.cfg.daemon.pattern_file or ""}"',
            "SMARTWELDD__DAEMON__LOG_FORMAT": '"json"', "SMARTWELDD__DAEMON__LOG_LEVEL": '"warning"'})
        if not self.cfg.daemon.pattern_file:
            env.pop("SMARTWELDD__DAEMON__PATTERN_FILE")
        env.update(self.extra_env)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "smartweldd", "hmi", "--config", self.config_path],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        lines: queue.Queue[str] = queue.Queue()

        def read() -> None:
            assert self.proc is not None and self.proc.stdout is not None
            for line in self.proc.stdout:
                self.output.append(line)
                lines.put(line)
            lines.put("")

        threading.Thread(target=read, name="hmi-output", daemon=True).start()
        while True:  # the HMI prints its address once it listens
            try:
                line = lines.get(timeout=timeout_s)
            except queue.Empty:
                raise RuntimeError(f"smartweldd hmi did not start: {''.join(self.output)}") from None
            if not line:
                raise RuntimeError(f"smartweldd hmi exited: {''.join(self.output)}")
            if "open http://" in line:
                return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc = None


class Browser:
    """A headless Chromium through chromedriver, 1280 x 800 (a 10" panel), with a fresh profile."""

    def __init__(self, width: int = 1280, height: int = 800) -> None:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        self._profile = tempfile.mkdtemp(prefix="smartweldd-chromium-")
        opts = webdriver.ChromeOptions()
        opts.binary_location = CHROMIUM
        for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--disable-dev-shm-usage", f"--window-size={width},{height}",
                     f"--user-data-dir={self._profile}"):
            opts.add_argument(flag)
        self.driver = webdriver.Chrome(options=opts, service=Service(CHROMEDRIVER))
        # the page's own size, whatever the (headless) window chrome takes
        self.driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", {
            "width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})

    def close(self) -> None:
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self._profile, ignore_errors=True)


# ------------------------------------------------------------------------------------ page helpers
def page_js(driver: Any, expr: str) -> Any:
    return driver.execute_script(f"return {expr};")


def wait_page(driver: Any, expr: str, timeout_s: float = 20.0, what: str | None = None) -> Any:
    """Wait (event-polled by WebDriver, bounded) until the page's JavaScript ``expr`` is truthy."""
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.support.ui import WebDriverWait

    try:
        return WebDriverWait(driver, timeout_s, poll_frequency=0.05).until(lambda d: page_js(d, expr))
    except TimeoutException:
        state = page_js(driver, "hmi.status && hmi.status.state")
        raise AssertionError(f"page: {what or expr} not true within {timeout_s} s (state {state}, daemon "
                             f"{page_js(driver, 'hmi.daemon')}, ws {page_js(driver, 'hmi.wsState')})") from None


def wait_state(driver: Any, state: str, timeout_s: float = 20.0) -> None:
    wait_page(driver, f"hmi.wsState === 'up' && hmi.daemon === 'up' && hmi.status && "
                      f"hmi.status.state === '{state}' && document.getElementById('state').dataset.state === "
                      f"'{state}'", timeout_s, what=f"state {state} shown")


def click(driver: Any, element_id: str) -> None:
    driver.find_element("id", element_id).click()


def enabled(driver: Any, element_id: str) -> bool:
    return bool(driver.find_element("id", element_id).is_enabled())


def text(driver: Any, element_id: str) -> str:
    return str(driver.find_element("id", element_id).text)


def wait_seen(driver: Any, state: str, timeout_s: float = 20.0) -> None:
    """Wait until the page has shown ``state`` at some point (a short state can be over before a poll)."""
    wait_page(driver, f"hmi.stats.transitions.some(t => t.state === '{state}')", timeout_s,
              what=f"state {state} seen")


def wait_homed_ready(driver: Any, timeout_s: float = 40.0) -> None:
    """After a demonstration: ready with the robot homed (processing may finish before or after the operator
    ends lead-through; either way a homing follows the last recording)."""
    wait_page(driver, "(() => { const s = hmi.stats.transitions.map(t => t.state);"
                      " const r = s.lastIndexOf('recording');"
                      " return r >= 0 && s.slice(r).includes('homing') && hmi.status.state === 'ready'"
                      " && s[s.length - 1] === 'ready' && hmi.program"
                      " && hmi.program.demo_id === hmi.status.demo_id; })()", timeout_s,
              what="ready after homing, program drawn")


def press(driver: Any, element_id: str, timeout_s: float = 5.0) -> None:
    """Click a button once it is enabled (the state that enables it may be a frame away)."""
    wait_page(driver, f"!document.getElementById('{element_id}').disabled", timeout_s,
              what=f"{element_id} enabled")
    click(driver, element_id)
