"""The cell the daemon tests run against: config/sim.toml with a short open seam, and status predicates.

One definition, so that a test file states only what it changes (a slower sim, a longer peer timeout) and why.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from smartweldd.adapters.zenoh_api import ClientEvent
from smartweldd.api.models import Status
from smartweldd.config import Config, load_config

REPO = Path(__file__).resolve().parents[1]
SIM_TOML = REPO / "config" / "sim.toml"


def sim_config(tmp_path: Path, *, speed: float = 15.0, link: dict[str, Any] | None = None,
               weld: dict[str, Any] | None = None, **daemon: Any) -> Config:
    """config/sim.toml with the open seam of seed 1 (a 9.7 s demonstration) at ``speed`` times real time, one
    workpiece, no plots, data in ``tmp_path``; ``link``, ``weld`` and ``daemon`` override those sections."""
    cfg = load_config(SIM_TOML, environ={})
    return cfg.model_copy(update={
        "sim": cfg.sim.model_copy(update={"family": "open", "seed": 1, "speed_factor": speed}),
        "link": cfg.link.model_copy(update=link or {}),
        "weld": cfg.weld.model_copy(update=weld or {}),
        "daemon": cfg.daemon.model_copy(update={"data_dir": str(tmp_path), "pattern_file": None,
                                                "write_plots": False, **daemon}),
    })


def status_is(state: str, link: str | None = None) -> Callable[[ClientEvent], bool]:
    """A ``ZenohClient.wait_for`` predicate: a status in ``state`` (and with the controller link ``link``)."""
    def pred(ev: ClientEvent) -> bool:
        st = ev.payload
        return isinstance(st, Status) and st.state == state and (link is None or st.controller_link == link)
    return pred
