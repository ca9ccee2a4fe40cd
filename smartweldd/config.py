"""Configuration: one TOML file validated by frozen pydantic models that forbid unknown keys.

Every section has defaults for a real cell PC (see ``config/smartweldd.toml``, which documents each key).
Environment variables override values: ``SMARTWELDD__<SECTION>__<KEY>=value`` (double underscores, case
insensitive; values are parsed as TOML scalars, so ``8.5``, ``true`` and ``"text"`` all work).

Each section is owned by one part of the tree; add keys to your own section only.
"""

from __future__ import annotations

import ipaddress
import os
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from smartweldd.errors import ConfigError
from smartweldd.kinematics import RobotModel


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CrossedKeys(ValueError):
    """Two or more keys of one section that are each valid but contradict each other.

    Raised inside a section's ``model_validator``; :func:`parse_config` turns it into a ConfigError naming
    every key involved (pydantic alone would only name the section).
    """

    def __init__(self, keys: Sequence[str], message: str) -> None:
        self.keys = tuple(keys)
        super().__init__(message)


def _check_range(section: _Section, name: str) -> None:
    lo, hi = getattr(section, name)
    if not lo < hi:
        raise CrossedKeys([name], f"{name} = ({lo:g}, {hi:g}) is inverted or empty: the first value must be "
                                  "below the second")


#: transports a Zenoh endpoint may name (zenoh 1.x locators ``<proto>/<address>[?metadata][#config]``)
_ZENOH_IP_PROTOS = frozenset({"tcp", "udp", "tls", "quic", "ws"})
_ZENOH_OTHER_PROTOS = frozenset({"unixsock-stream", "unixpipe", "serial", "vsock"})


def zenoh_endpoint_problem(endpoint: str) -> str | None:
    """Why ``endpoint`` is not a Zenoh endpoint we can listen on or connect to, or None when it parses.

    Checked here, at load time, because zenoh itself reports a bad endpoint only when the session opens, as a
    bare exception that does not say which config key held it.
    """
    locator = endpoint.split("#", 1)[0].split("?", 1)[0]
    proto, sep, address = locator.partition("/")
    if not sep or not address:
        return "expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447"
    if proto in _ZENOH_OTHER_PROTOS:
        return None
    if proto not in _ZENOH_IP_PROTOS:
        known = ", ".join(sorted(_ZENOH_IP_PROTOS | _ZENOH_OTHER_PROTOS))
        return f"unknown protocol {proto!r} (known: {known})"
    host, colon, port = address.rpartition(":")
    if not colon or not host:
        return "expected <host>:<port> after the protocol"
    if host.startswith("[") != host.endswith("]"):
        return f"unbalanced brackets in the IPv6 address {host!r}"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        return f"port {port!r} is not a number in 0..65535"
    return None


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
                raise CrossedKeys(["joint_min_deg", "joint_max_deg"],
                                  f"J{i + 1}: joint_min_deg = {lo:g} is not below joint_max_deg = {hi:g}")
        for i, v in enumerate(self.joint_speed_max_deg_s):
            if not v > 0:
                raise CrossedKeys(["joint_speed_max_deg_s"], f"J{i + 1}: speed limit {v:g} deg/s must be above 0")
        # J6 of home is replaced by +-180 clamped to the J6 limits (program.py), so only J1..J5 are checked
        for i in range(5):
            lo, hi, h = self.joint_min_deg[i], self.joint_max_deg[i], self.home_deg[i]
            if not lo <= h <= hi:
                raise CrossedKeys(["home_deg", "joint_min_deg", "joint_max_deg"],
                                  f"J{i + 1}: home_deg = {h:g} is outside the joint limits [{lo:g}, {hi:g}]")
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

    @model_validator(mode="after")
    def _check_ranges(self) -> WorkspaceConfig:
        for name in ("x_mm", "y_mm", "z_mm"):
            _check_range(self, name)
        if self.weld_speed_min_mm_s > self.weld_speed_max_mm_s:
            raise CrossedKeys(["weld_speed_min_mm_s", "weld_speed_max_mm_s"],
                              f"weld_speed_min_mm_s = {self.weld_speed_min_mm_s:g} is above "
                              f"weld_speed_max_mm_s = {self.weld_speed_max_mm_s:g}")
        return self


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


class TorchConfig(_Section):
    """How the torch is held along the seam (owned by smartweldd/pipeline/torch.py).

    Angles are in the seam frame (tangent, normal = up x tangent, up), so they replicate with every copy of
    the workpiece. ``work_angle_deg`` tips the torch body towards the normal (the left of the travel
    direction) for positive values, towards the right for negative ones, in the plane across the seam;
    ``travel_angle_deg`` tips it along the seam, behind the tip for ``push`` and ahead of it for ``drag``.
    """

    #: vertical: the thesis's torch (straight down); fixed: the angles below everywhere; demonstrated: a work
    #: and travel angle fitted per primitive from the recording, the angles below being the nominal
    mode: Literal["vertical", "fixed", "demonstrated"] = "vertical"
    work_angle_deg: float = Field(0.0, ge=-75.0, le=75.0)
    travel_angle_deg: float = Field(0.0, ge=0.0, le=45.0)
    travel: Literal["push", "drag"] = "push"
    #: demonstrated: a fitted angle within this of the nominal is operator wobble and becomes the nominal
    snap_deg: float = Field(2.5, ge=0.0, le=20.0)
    #: demonstrated: samples this near a primitive's ends are left out of its fit (the operator changes the
    #: angle there)
    blend_mm: float = Field(5.0, ge=0.0)


class WeaveSettings(_Section):
    """Weaving across the seam, executed as generated motion (docs/welding.md says why)."""

    #: none, zigzag (straight across), v (a V: out and back to the centre line) or triangular (a triangle:
    #: out left, across to the right, back to the centre)
    pattern: Literal["none", "zigzag", "v", "triangular"] = "none"
    width_mm: float = Field(0.0, ge=0.0, le=30.0)
    frequency_hz: float = Field(1.0, gt=0.0, le=10.0)
    dwell_left_s: float = Field(0.0, ge=0.0, le=2.0)
    dwell_centre_s: float = Field(0.0, ge=0.0, le=2.0)
    dwell_right_s: float = Field(0.0, ge=0.0, le=2.0)


class SegmentWeld(_Section):
    """Weld data for one segment (index in travel order of the demonstrated seam), overriding [weld]."""

    segment: int = Field(ge=0)
    wire_feed_m_min: float | None = Field(None, gt=0.0, le=30.0)
    voltage_v: float | None = Field(None, gt=0.0, le=50.0)
    job: int | None = Field(None, ge=0, le=255)
    speed_mm_s: float | None = Field(None, gt=0.0)
    stitch_bead_mm: float | None = Field(None, ge=0.0)
    stitch_gap_mm: float | None = Field(None, ge=0.0)
    weave: WeaveSettings | None = None


class WeldConfig(_Section):
    """The weld process (owned by smartweldd/pipeline/weld.py): arc on and off, weld data, stitch, weave."""

    #: none: the thesis's torch mock-up, no process in the program; arc: strike the arc on every weld;
    #: dry_run: the same program with the arc off (a first test on a new part)
    process: Literal["none", "arc", "dry_run"] = "none"
    preflow_s: float = Field(0.3, ge=0.0, le=10.0)
    #: the arc-established input must come this soon after the torch trigger, else the program stops
    arc_start_timeout_s: float = Field(2.0, gt=0.0, le=30.0)
    crater_fill_s: float = Field(0.4, ge=0.0, le=10.0)
    burnback_s: float = Field(0.1, ge=0.0, le=2.0)
    postflow_s: float = Field(0.5, ge=0.0, le=10.0)
    wire_feed_m_min: float = Field(8.0, gt=0.0, le=30.0)
    voltage_v: float = Field(21.0, gt=0.0, le=50.0)
    #: a synergic job number on the power source; when set it replaces wire feed and voltage
    job: int | None = Field(None, ge=0, le=255)
    #: stitch welding: beads this long with gaps between (0 = a continuous weld)
    stitch_bead_mm: float = Field(0.0, ge=0.0)
    stitch_gap_mm: float = Field(0.0, ge=0.0)
    weave: WeaveSettings = WeaveSettings()
    #: per-segment overrides, e.g. [{segment = 2, weave = {pattern = "zigzag", width_mm = 4}}]
    segments: tuple[SegmentWeld, ...] = ()
    #: controller signals driven by the RAPID program
    do_torch: str = Field("doWeldTorch", pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$")
    do_gas: str = Field("doWeldGas", pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$")
    #: a group output carrying the job number, or an analogue output carrying the wire feed (m/min)
    go_job: str = Field("goWeldJob", pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$")
    ao_wire_feed: str = Field("aoWireFeed", pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$")
    ao_voltage: str = Field("aoWeldVoltage", pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$")
    di_arc_ok: str = Field("diArcEst", pattern=r"^[A-Za-z][A-Za-z0-9_]{0,31}$")

    @model_validator(mode="after")
    def _check(self) -> WeldConfig:
        if (self.stitch_bead_mm > 0) != (self.stitch_gap_mm > 0):
            raise ValueError("stitch_bead_mm and stitch_gap_mm must both be set (or both 0)")
        seen = set()
        for s in self.segments:
            if s.segment in seen:
                raise ValueError(f"segment {s.segment} appears twice in weld.segments")
            seen.add(s.segment)
        return self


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
    #: the socket joint stream's rate: 100 Hz (a 10 ms timed RAPID loop) at most, as public RAPID state servers
    #: keep; both controllers clamp STREAM's period to protocol.constants.STREAM_PERIOD_MIN_MS..MAX_MS
    stream_rate_hz: float = Field(100.0, ge=10, le=100)
    #: how long a command waits for its ACK, and an upload for the ACK of UPLOAD_END
    command_timeout_s: float = Field(2.0, gt=0)
    upload_timeout_s: float = Field(10.0, gt=0)
    #: how long homing may take before the link gives up waiting for HOME_DONE
    home_timeout_s: float = Field(120.0, gt=0)
    #: events buffered for a slow consumer; beyond it the oldest joint samples are dropped (and counted)
    event_queue_size: int = Field(8192, ge=16)
    #: where the joint samples come from: "socket" (JOINTS on the stream channel at stream_rate_hz) or "egm"
    #: (ABB EGM position feedback over UDP every egm_period_ms, 250 Hz at 4 ms; needs the controller's EGM
    #: option, rapid/README.md). Commands, buttons and STATE stay on the TCP channels either way.
    stream: Literal["socket", "egm"] = "socket"
    #: the daemon's address for EGM datagrams (the controller's UdpUc device sends to it); only datagrams from
    #: link.host are used
    egm_bind: str = "0.0.0.0"
    #: the UDP port of EGM datagrams: the RemotePortNumber of the controller's UdpUc device (6510 in ABB's
    #: examples)
    egm_port: int = Field(6510, ge=1, le=65535)
    #: EGMStreamStart \SampleRate (ms): 4 ms (250 Hz) or a multiple of it; SW_EGM_SAMPLE_MS in the RAPID
    egm_period_ms: int = Field(4, ge=4, le=1000)

    @model_validator(mode="after")
    def _check_crossed(self) -> LinkConfig:
        if self.command_port == self.stream_port:
            raise CrossedKeys(["command_port", "stream_port"],
                              f"command_port and stream_port are both {self.command_port}: the two channels "
                              "need two ports")
        # the peer must see at least two heartbeats inside its timeout, or one late packet drops the link
        if not self.heartbeat_s * 2 <= self.peer_timeout_s:
            raise CrossedKeys(["heartbeat_s", "peer_timeout_s"],
                              f"heartbeat_s = {self.heartbeat_s:g} must be at most half of peer_timeout_s = "
                              f"{self.peer_timeout_s:g}, or the peer times out between heartbeats")
        if self.backoff_initial_s > self.backoff_max_s:
            raise CrossedKeys(["backoff_initial_s", "backoff_max_s"],
                              f"backoff_initial_s = {self.backoff_initial_s:g} is above backoff_max_s = "
                              f"{self.backoff_max_s:g}")
        self._check_egm()
        return self

    def _check_egm(self) -> None:
        if self.egm_period_ms % 4:
            raise CrossedKeys(["egm_period_ms"], f"egm_period_ms = {self.egm_period_ms} is not a multiple of 4: "
                              "EGMStreamStart \\SampleRate takes 4 ms or a multiple of it")
        try:
            bind = ipaddress.ip_address(self.egm_bind)
        except ValueError:
            raise CrossedKeys(["egm_bind"], f"egm_bind = {self.egm_bind!r} is not an IP address") from None
        if self.stream != "egm":
            return
        if not self.peer_timeout_s * 1000 >= 2 * self.egm_period_ms:
            raise CrossedKeys(["peer_timeout_s", "egm_period_ms"],
                              f"peer_timeout_s = {self.peer_timeout_s:g} is shorter than two EGM periods "
                              f"({self.egm_period_ms} ms): one late datagram would drop the link")
        # a controller on loopback (the sim, a virtual controller) sends from and to 127.0.0.1: a socket bound
        # to another address never sees its datagrams
        if is_loopback_host(self.host) and not (bind.is_loopback or bind.is_unspecified):
            raise CrossedKeys(["host", "egm_bind"],
                              f"host = {self.host!r} is on loopback but egm_bind = {self.egm_bind!r} is not: "
                              "the controller's datagrams would never arrive")


class SimConfig(_Section):
    """The built-in simulated controller (owned by smartweldd/sim)."""

    enabled: bool = False
    speed_factor: float = Field(1.0, gt=0)
    family: str = "rounded_rect"
    seed: int = 1
    recording: str | None = None


class ZenohTlsConfig(_Section):
    """TLS for ``tls/`` endpoints (Zenoh's ``transport/link/tls``). PEM files; ``smartweldd certs`` makes them.

    The same keys serve both sides: a listening daemon presents ``certificate``/``private_key`` to HMIs and,
    with ``enable_mtls``, demands a client certificate signed by ``root_ca_certificate``; a connecting client
    checks the daemon against ``root_ca_certificate`` and presents its own ``certificate`` (its common name is
    the identity the access-control rules name)."""

    root_ca_certificate: str | None = None
    certificate: str | None = None
    private_key: str | None = None
    #: listener: refuse clients without a certificate from root_ca_certificate (mutual TLS)
    enable_mtls: bool = False
    #: client: the daemon's certificate must name the host it is reached at (DNS or IP subjectAltName)
    verify_name_on_connect: bool = True

    @model_validator(mode="after")
    def _pairs(self) -> ZenohTlsConfig:
        if (self.certificate is None) != (self.private_key is None):
            raise ValueError("certificate and private_key go together")
        if self.enable_mtls and (self.root_ca_certificate is None or self.certificate is None):
            raise ValueError("enable_mtls needs root_ca_certificate, certificate and private_key")
        return self


class ZenohAuthConfig(_Section):
    """User/password authentication (Zenoh's ``transport/auth/usrpwd``).

    A listening daemon checks HMIs against ``dictionary_file`` (one ``user:password`` per line, readable
    only by the daemon's user); a client logs in with ``user`` and ``password`` or ``password_file``."""

    user: str | None = Field(None, min_length=1, pattern=r"^[^:\s]+$")
    password: str | None = Field(None, min_length=1)
    #: a file holding the password (first line), so the password stays out of the config and the environment
    password_file: str | None = None
    dictionary_file: str | None = None

    @model_validator(mode="after")
    def _one_password(self) -> ZenohAuthConfig:
        if self.password is not None and self.password_file is not None:
            raise ValueError("give password or password_file, not both")
        if (self.password is not None or self.password_file is not None) and self.user is None:
            raise ValueError("a password needs a user")
        return self


class ZenohAccessConfig(_Section):
    """Zenoh ``access_control`` by role (smartweldd/api/access.py builds the rules; docs/security.md).

    Each list holds identities: a user name (``zenoh.auth``) or a certificate common name (mTLS). A remote
    session that matches none is denied everything (default deny)."""

    enabled: bool = False
    #: may publish on the cell's keys, declare its queryables and hold its liveliness token (a daemon that
    #: joins a plant router; a daemon that is the router itself is not subject to its own rules)
    daemons: list[str] = Field(default_factory=lambda: ["smartweldd-daemon"])
    #: may execute, home, discard, reprocess and set_pattern, and everything a viewer may
    operators: list[str] = Field(default_factory=list)
    #: may subscribe to status, movelist, path, progress, alive and call get_status, get_movelist
    viewers: list[str] = Field(default_factory=list)
    #: may only abort (e.g. a stop button panel); every identity in the lists above may abort as well
    stoppers: list[str] = Field(default_factory=list)


class ZenohConfig(_Section):
    """The Zenoh HMI API (owned by smartweldd/adapters/zenoh_server.py and zenoh_client.py)."""

    mode: Literal["peer", "router", "client"] = "router"
    #: loopback by default: listening on a plant network needs TLS/mTLS or a password (see allow_insecure)
    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    prefix: str = "smartweld"
    status_heartbeat_s: float = Field(1.0, gt=0)
    path_decimation_hz: float = Field(10.0, gt=0)
    #: bound on the daemon's handling of one HMI command; past it the HMI gets a "timeout" error reply
    command_timeout_s: float = Field(5.0, gt=0)
    #: start even though a listener off loopback takes unauthenticated clients (warned at every start)
    allow_insecure: bool = False
    #: a command payload larger than this is refused before it is parsed (bytes)
    max_payload_bytes: int = Field(65536, ge=1024)
    #: JSON nested deeper than this is refused before it is parsed
    max_json_depth: int = Field(16, ge=4, le=64)
    #: per client and command: sustained commands per second, and the burst allowed on top
    rate_limit_per_s: float = Field(20.0, gt=0)
    rate_burst: int = Field(40, ge=1)
    #: commands being handled at once; past it a command is answered "busy" at once (bounded memory)
    max_inflight: int = Field(32, ge=1)
    tls: ZenohTlsConfig = ZenohTlsConfig()
    auth: ZenohAuthConfig = ZenohAuthConfig()
    access: ZenohAccessConfig = ZenohAccessConfig()

    @model_validator(mode="after")
    def _check_endpoints(self) -> ZenohConfig:
        for name in ("listen", "connect"):
            for i, ep in enumerate(getattr(self, name)):
                problem = zenoh_endpoint_problem(ep)
                if problem:
                    raise CrossedKeys([f"{name}[{i}]"], f"{ep!r} is not a Zenoh endpoint: {problem}")
        return self

    def authenticated_listener(self) -> bool:
        """True when a listener can only be used by an authenticated client: mutual TLS on every listen
        endpoint, or a user/password dictionary (Zenoh refuses a session without valid credentials)."""
        if self.auth.dictionary_file is not None:
            return True
        return bool(self.tls.enable_mtls) and all(
            endpoint_protocol(e) in ("tls", "quic") for e in self.listen)

    def insecure_listeners(self) -> list[str]:
        """The listen endpoints off loopback that take unauthenticated clients ([] when none)."""
        if self.mode == "client" or self.authenticated_listener():
            return []
        return [e for e in self.listen if not endpoint_is_local(e)]


def endpoint_protocol(endpoint: str) -> str:
    return endpoint.split("/", 1)[0].lower()


def endpoint_host(endpoint: str) -> str:
    """The host part of a Zenoh locator ``proto/host:port[?cfg][#meta]`` (``[::1]`` without brackets)."""
    addr = endpoint.split("/", 1)[1] if "/" in endpoint else endpoint
    addr = addr.split("#", 1)[0].split("?", 1)[0]
    if addr.startswith("["):
        return addr[1:addr.find("]")] if "]" in addr else addr
    return addr.rsplit(":", 1)[0] if ":" in addr else addr


def is_loopback_host(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name other than localhost may resolve anywhere


def endpoint_is_local(endpoint: str) -> bool:
    """True for loopback TCP/UDP/TLS/QUIC/WS endpoints and for unix sockets and pipes (this machine only)."""
    if endpoint_protocol(endpoint) in ("unixsock-stream", "unixpipe"):
        return True
    return is_loopback_host(endpoint_host(endpoint))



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
    #: bound on one processing job (s): past it the worker process is killed and the cell faults naming this key
    processing_timeout_s: float = Field(120.0, gt=0)
    #: a new recording starts only with this much free space in data_dir (MB); else the HMI is told why
    min_free_mb: float = Field(500.0, ge=0)
    #: retention: the oldest demonstrations are deleted beyond this total size of data_dir (MB; 0 = no cap)
    retention_max_mb: float = Field(20000.0, ge=0)
    #: retention: demonstrations older than this are deleted (days; 0 = kept forever)
    retention_max_age_days: float = Field(90.0, ge=0)
    #: flush the demonstration's MCAP chunk this often (s): what a crash can lose at most
    mcap_flush_s: float = Field(1.0, gt=0, le=60.0)
    #: log level of the daemon (debug, info, warning, error)
    log_level: Literal["debug", "info", "warning", "error"] = "info"


class HmiConfig(_Section):
    """The browser HMI, ``smartweldd hmi`` (owned by smartweldd/hmi)."""

    #: address the HTTP server binds; 127.0.0.1 keeps it on the cell PC (a touch panel on the same machine)
    host: str = "127.0.0.1"
    port: int = Field(8470, ge=1, le=65535)
    #: the daemon's Zenoh endpoints; empty = the daemon's own ``zenoh.listen`` (0.0.0.0 read as 127.0.0.1)
    connect: list[str] = Field(default_factory=list)
    #: no status for this long (s) shows the daemon as stale (the heartbeat is ``zenoh.status_heartbeat_s``)
    stale_after_s: float = Field(3.5, gt=0)
    #: demonstrations listed in the history, newest first
    history_size: int = Field(20, ge=1, le=500)


class FoxgloveConfig(_Section):
    """The live Foxglove view (owned by smartweldd/adapters/foxglove_live.py; docs/diagnostics.md)."""

    #: serve the MCAP channels live over the Foxglove WebSocket protocol while the daemon runs
    live: bool = False
    #: address the WebSocket server binds; 127.0.0.1 keeps the view on the cell PC (it has no login)
    host: str = "127.0.0.1"
    #: its TCP port (8765 is Foxglove's default; 0 = any free port, as tests use)
    port: int = Field(8765, ge=0, le=65535)
    #: messages queued per viewer before the oldest is dropped: a slow viewer never slows the cell
    backlog: int = Field(1024, ge=16, le=1_000_000)


class Config(_Section):
    robot: RobotConfig = RobotConfig()
    workspace: WorkspaceConfig = WorkspaceConfig()
    pipeline: PipelineConfig = PipelineConfig()
    link: LinkConfig = LinkConfig()
    sim: SimConfig = SimConfig()
    zenoh: ZenohConfig = ZenohConfig()
    daemon: DaemonConfig = DaemonConfig()
    hmi: HmiConfig = HmiConfig()
    torch: TorchConfig = TorchConfig()
    weld: WeldConfig = WeldConfig()
    foxglove: FoxgloveConfig = FoxgloveConfig()

    @model_validator(mode="after")
    def _zenoh_listener_is_safe(self) -> Config:
        # issue 12: an anonymous client on the plant network could move the robot
        bad = self.zenoh.insecure_listeners()
        if bad and not self.zenoh.allow_insecure:
            raise CrossedKeys(["zenoh.listen"], f"{', '.join(bad)} is off loopback and takes unauthenticated "
                              "clients: use a tls/ endpoint with zenoh.tls.enable_mtls, or "
                              "zenoh.auth.dictionary_file, or set zenoh.allow_insecure = true")
        return self

    @model_validator(mode="after")
    def _egm_port_is_free(self) -> Config:
        # the daemon binds link.egm_port for UDP itself; a Zenoh UDP listener of its own on that port would
        # take the controller's datagrams, or fail to start
        if self.link.stream == "egm":
            for i, ep in enumerate(self.zenoh.listen):
                proto, _, address = ep.split("#", 1)[0].split("?", 1)[0].partition("/")
                if proto in ("udp", "quic") and address.rpartition(":")[2] == str(self.link.egm_port):
                    raise CrossedKeys(["link.egm_port", f"zenoh.listen[{i}]"],
                                      f"link.egm_port = {self.link.egm_port} is also the UDP port of the Zenoh "
                                      f"listener {ep!r}: the two would fight over the controller's datagrams")
        return self

    @model_validator(mode="after")
    def _auto_confirm_only_on_the_local_sim(self) -> Config:
        # executing without a person's confirmation is acceptable only when no real robot can be reached
        if self.daemon.auto_confirm and not (self.sim.enabled and is_loopback_host(self.link.host)):
            raise CrossedKeys(["daemon.auto_confirm"],
                              "executes without an operator's confirmation: it is allowed only with "
                              "sim.enabled = true and link.host on loopback (127.0.0.1), "
                              f"not with sim.enabled = {str(self.sim.enabled).lower()}, "
                              f"link.host = {self.link.host!r}")
        return self


ENV_PREFIX = "SMARTWELDD__"


def _apply_env(data: dict[str, Any], environ: dict[str, str]) -> dict[str, str]:
    """Merge the ``SMARTWELDD__...`` overrides into ``data``; return {dotted key: variable name} of each."""
    origin: dict[str, str] = {}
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
        origin[".".join(parts)] = name
    return origin


def _deep_copy_tables(data: dict[str, Any]) -> dict[str, Any]:
    # the overrides write into nested tables; never into the caller's
    return {k: _deep_copy_tables(v) if isinstance(v, dict) else v for k, v in data.items()}


def parse_config(data: dict[str, Any], *, source: str = "<config>",
                 environ: dict[str, str] | None = None) -> Config:
    """Validate a config mapping (plus environment overrides). Raises ConfigError naming the key.

    A value that came from an environment variable is blamed on that variable, not on the file.
    """
    data = _deep_copy_tables(data)
    origin = _apply_env(data, dict(os.environ) if environ is None else environ)
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = [str(x) for x in err["loc"]]
        crossed = (err.get("ctx") or {}).get("error")
        if isinstance(crossed, CrossedKeys):
            keys = [".".join([*loc, k]) for k in crossed.keys]
            message = f"contradicting values: {crossed}"
        else:
            keys = [".".join(loc)]
            message = ("unknown config key" if err["type"] == "extra_forbidden"
                       else f"invalid value: {err['msg']}")
        # the first key that an environment variable set (a list index such as listen[0] maps to its list)
        blamed = next((origin[k.split("[")[0]] for k in keys if k.split("[")[0] in origin), None)
        where = f"environment variable {blamed}" if blamed else source
        raise ConfigError(message, path=where, key=", ".join(keys)) from exc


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
