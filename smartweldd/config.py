"""Configuration: one TOML file validated by frozen pydantic models that forbid unknown keys.

Every section has defaults for a real cell PC (see ``config/smartweldd.toml``, which documents each key).
Environment variables override values: ``SMARTWELDD__<SECTION>__<KEY>=value`` (double underscores, case
insensitive; values are parsed as TOML scalars, so ``8.5``, ``true`` and ``"text"`` all work).

Each section is owned by one part of the tree; add keys to your own section only.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from smartweldd.errors import ConfigError
from smartweldd.kinematics import RobotModel


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Six = tuple[float, float, float, float, float, float]


class RobotConfig(_Section):
    """The GoFa model (thesis Table 2.1) and its limits."""

    dh_offset_deg: Six = (0.0, -90.0, 0.0, 0.0, 0.0, 0.0)
    dh_alpha_deg: Six = (-90.0, 0.0, -90.0, 90.0, -90.0, 0.0)
    dh_d_mm: Six = (265.0, 0.0, 0.0, 470.0, 0.0, 101.0)
    dh_a_mm: Six = (0.0, 440.0, 110.0, 0.0, 80.0, 0.0)
    tool_mm: tuple[float, float, float] = (32.7, 0.0, 165.54)
    joint_min_deg: Six = (-180.0, -180.0, -225.0, -180.0, -180.0, -270.0)
    joint_max_deg: Six = (180.0, 180.0, 85.0, 180.0, 180.0, 270.0)
    #: axis speed limits (deg/s), used by the simulator and the feasibility check of MoveJ durations
    joint_speed_max_deg_s: Six = (125.0, 125.0, 140.0, 200.0, 200.0, 200.0)
    #: home joints (deg); J6 is replaced by -180 (cw demonstrations) or +180 (ccw), thesis 3.1
    home_deg: Six = (0.0, 0.0, 30.0, 0.0, 60.0, -180.0)

    @model_validator(mode="after")
    def _check_limits(self) -> RobotConfig:
        for i, (lo, hi) in enumerate(zip(self.joint_min_deg, self.joint_max_deg, strict=True)):
            if lo >= hi:
                raise ValueError(f"joint_min_deg[{i}] (J{i + 1}) = {lo} is not below joint_max_deg = {hi}")
        return self

    def model(self) -> RobotModel:
        return RobotModel(
            offset_deg=self.dh_offset_deg, alpha_deg=self.dh_alpha_deg, d_mm=self.dh_d_mm, a_mm=self.dh_a_mm,
            tool_mm=self.tool_mm, lower_deg=self.joint_min_deg, upper_deg=self.joint_max_deg,
        )


class WorkspaceConfig(_Section):
    """Box (mm, base frame) every commanded TCP point must stay inside, and the speed limits."""

    x_mm: tuple[float, float] = (100.0, 950.0)
    y_mm: tuple[float, float] = (-800.0, 800.0)
    z_mm: tuple[float, float] = (-50.0, 900.0)
    weld_speed_min_mm_s: float = Field(0.5, gt=0)
    weld_speed_max_mm_s: float = Field(50.0, gt=0)
    #: speed of approach/depart/MoveJ motions (mm/s), clamped by the controller too
    travel_speed_mm_s: float = Field(100.0, gt=0)


class PipelineConfig(_Section):
    """Parameters of the numeric pipeline (owned by smartweldd/pipeline)."""

    filter_window_s: float = Field(0.4, gt=0)
    dwell_speed_mm_s: float = Field(1.0, gt=0)
    min_dwell_s: float = Field(0.4, gt=0)
    #: a line shorter than this inside a stretch may be absorbed by a neighbour that explains both (mm)
    min_line_mm: float = Field(15.0, gt=0)
    min_arc_radius_mm: float = Field(8.0, gt=0)
    fit_tol_mm: float = Field(0.35, gt=0)
    corner_min_deg: float = Field(30.0, gt=0)
    #: extraction (smartweldd/pipeline/extract.py): a seam is closed when it ends this near its start (mm)
    closed_tol_mm: float = Field(5.0, gt=0)
    #: a dwell where the torch turns by this much about its axis marks a re-orientation (corner candidate)
    reorient_min_deg: float = Field(10.0, gt=0)
    #: a re-oriented dwell is a corner only if the tangent also turns by at least this much (a kink)
    kink_min_deg: float = Field(8.0, gt=0)
    #: neighbours whose tangents differ by less than this at a non-corner junction may be one primitive
    merge_max_deg: float = Field(8.0, gt=0)
    #: segmentation model selection: cost of starting a new line / arc (in units of squared-noise evidence)
    seg_penalty_line: float = Field(8.0, gt=0)
    seg_penalty_arc: float = Field(12.0, gt=0)
    max_arc_sweep_deg: float = Field(90.0, gt=0, le=179.0)
    approach_offset_mm: float = Field(50.0, gt=0)
    feas_step_mm: float = Field(1.0, gt=0, le=1.0)
    feas_step_deg: float = Field(1.0, gt=0, le=1.0)
    #: smallest Jacobian singular value (lengths in m) the feasibility check accepts; below: near-singular
    feas_min_manipulability: float = Field(0.02, ge=0)
    #: a joint stepping more than this between two <= 1 mm / 1 deg samples of a MoveL/MoveC: flip/singular
    feas_max_joint_step_deg: float = Field(5.0, gt=0)
    #: J6 margin (deg) the planner keeps from the joint limits in its analytic estimate before simulating
    plan_j6_margin_deg: float = Field(15.0, ge=0)


class LinkConfig(_Section):
    """The controller link (owned by smartweldd/adapters/link)."""

    host: str = "192.168.125.1"
    command_port: int = Field(11000, ge=1, le=65535)
    stream_port: int = Field(11001, ge=1, le=65535)
    heartbeat_s: float = Field(0.5, gt=0)
    peer_timeout_s: float = Field(2.0, gt=0)
    connect_timeout_s: float = Field(3.0, gt=0)
    backoff_initial_s: float = Field(0.2, gt=0)
    backoff_max_s: float = Field(5.0, gt=0)
    stream_rate_hz: float = Field(250.0, ge=100, le=250)
    #: how long a command waits for its ACK, and an upload for the ACK of UPLOAD_END
    command_timeout_s: float = Field(2.0, gt=0)
    upload_timeout_s: float = Field(10.0, gt=0)
    #: how long homing may take before the link gives up waiting for HOME_DONE
    home_timeout_s: float = Field(120.0, gt=0)
    #: events buffered for a slow consumer; beyond it the oldest joint samples are dropped (and counted)
    event_queue_size: int = Field(8192, ge=16)


class SimConfig(_Section):
    """The built-in simulated controller (owned by smartweldd/sim)."""

    enabled: bool = False
    speed_factor: float = Field(1.0, gt=0)
    family: str = "rounded_rect"
    seed: int = 1
    recording: str | None = None


class ZenohConfig(_Section):
    """The Zenoh HMI API (owned by smartweldd/adapters/zenoh)."""

    mode: Literal["peer", "router", "client"] = "router"
    listen: list[str] = Field(default_factory=lambda: ["tcp/0.0.0.0:7447"])
    connect: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    prefix: str = "smartweld"
    status_heartbeat_s: float = Field(1.0, gt=0)
    path_decimation_hz: float = Field(10.0, gt=0)
    #: bound on the daemon's handling of one HMI command; past it the HMI gets a "timeout" error reply
    command_timeout_s: float = Field(5.0, gt=0)


class DaemonConfig(_Section):
    """The cell daemon (owned by smartweldd/cell and smartweldd/daemon)."""

    cell_id: str = Field("cell1", pattern=r"^[A-Za-z0-9_\-]+$")
    data_dir: str = "/var/lib/smartweldd"
    #: only the sim config may set this: execute without an operator's confirmation
    auto_confirm: bool = False
    pattern_file: str | None = None
    log_format: Literal["auto", "json", "console"] = "auto"
    shutdown_timeout_s: float = Field(5.0, gt=0)
    #: how long one execution of the whole program may take before the daemon aborts it and faults
    execute_timeout_s: float = Field(1800.0, gt=0)
    #: write the diagnostic PNGs (smartweldd.diagnostics.plots) next to each MCAP file after processing
    write_plots: bool = True
    #: run the pipeline in a pre-warmed child process (off the daemon's GIL); false = in a thread
    process_in_subprocess: bool = True
    #: flush the demonstration's MCAP chunk this often (s): what a crash can lose at most
    mcap_flush_s: float = Field(1.0, gt=0)
    #: log level of the daemon (debug, info, warning, error)
    log_level: Literal["debug", "info", "warning", "error"] = "info"


class Config(_Section):
    robot: RobotConfig = RobotConfig()
    workspace: WorkspaceConfig = WorkspaceConfig()
    pipeline: PipelineConfig = PipelineConfig()
    link: LinkConfig = LinkConfig()
    sim: SimConfig = SimConfig()
    zenoh: ZenohConfig = ZenohConfig()
    daemon: DaemonConfig = DaemonConfig()


ENV_PREFIX = "SMARTWELDD__"


def _apply_env(data: dict[str, Any], environ: dict[str, str]) -> dict[str, Any]:
    for name, raw in environ.items():
        if not name.upper().startswith(ENV_PREFIX):
            continue
        parts = [p.lower() for p in name[len(ENV_PREFIX):].split("__") if p]
        if len(parts) < 2:
            raise ConfigError(f"environment variable {name} must look like SMARTWELDD__SECTION__KEY")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        node = data
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"environment variable {name}: {p!r} is not a section")
        node[parts[-1]] = value
    return data


def parse_config(data: dict[str, Any], *, source: str = "<config>",
                 environ: dict[str, str] | None = None) -> Config:
    """Validate a config mapping (plus environment overrides). Raises ConfigError naming the key."""
    data = _apply_env(dict(data), dict(os.environ) if environ is None else environ)
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(x) for x in err["loc"])
        if err["type"] == "extra_forbidden":
            raise ConfigError("unknown config key", path=source, key=key) from exc
        raise ConfigError(f"invalid value: {err['msg']}", path=source, key=key) from exc


def load_config(path: str | Path | None, *, environ: dict[str, str] | None = None) -> Config:
    """Load and validate a TOML config file; None gives the defaults (plus environment overrides)."""
    if path is None:
        return parse_config({}, environ=environ)
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config: {exc.strerror}", path=str(p)) from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", path=str(p)) from exc
    return parse_config(data, source=str(p), environ=environ)
