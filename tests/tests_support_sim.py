"""The sim cell config the reliability tests share (not a test module)."""

from __future__ import annotations

from pathlib import Path

from smartweldd.config import Config, load_config

SIM_TOML = Path(__file__).resolve().parents[1] / "config" / "sim.toml"


def sim_config(tmp_path: Path, **daemon: object) -> Config:
    """config/sim.toml on the open-seam demonstration, data in ``tmp_path``, no auto-execute, ``daemon`` keys."""
    cfg = load_config(SIM_TOML, environ={})
    return cfg.model_copy(update={
        "sim": cfg.sim.model_copy(update={"family": "open", "seed": 1, "speed_factor": 15.0}),
        "daemon": cfg.daemon.model_copy(update={"data_dir": str(tmp_path), "pattern_file": None,
                                                "write_plots": False, "auto_confirm": False, **daemon}),
    })
