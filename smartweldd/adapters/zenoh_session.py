"""Opening Zenoh sessions for the daemon and its clients: the network, TLS, user/password and access control,
all set explicitly (Zenoh's defaults listen on every interface and scout by multicast, which on a plant
network would join whatever else is there). Shared by :mod:`.zenoh_server` and :mod:`.zenoh_client`.

The security keys are Zenoh's own (DEFAULT_CONFIG.json5 of zenoh 1.x):
``transport/link/tls/{root_ca_certificate, listen_certificate, listen_private_key, connect_certificate,
connect_private_key, enable_mtls, verify_name_on_connect}``, ``transport/auth/usrpwd/{user, password,
dictionary_file}`` and ``access_control`` (see smartweldd/api/access.py and docs/security.md).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

from smartweldd.api.access import RoleMembers, access_control
from smartweldd.api.models import ApiModel
from smartweldd.config import ZenohAuthConfig, ZenohConfig, ZenohTlsConfig
from smartweldd.errors import ConfigError, LinkError


class ApiError(LinkError):
    """A Zenoh API call failed: the session could not open, or a command got no (usable) answer."""


def encoding(model: type[ApiModel]) -> zenoh.Encoding:
    """``application/json;smartweld.Status/1`` and the like: lets any Zenoh tool tell the payloads apart."""
    return zenoh.Encoding.APPLICATION_JSON.with_schema(model.SCHEMA)


def _readable(path: str, key: str) -> str:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"file {path!r} does not exist or is not a file", key=key)
    try:
        p.open("rb").close()
    except OSError as exc:
        raise ConfigError(f"cannot read {path!r}: {exc.strerror}", key=key) from exc
    return str(p)


def read_password(auth: ZenohAuthConfig) -> str | None:
    if auth.password is not None:
        return auth.password
    if auth.password_file is None:
        return None
    path = _readable(auth.password_file, "zenoh.auth.password_file")
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    if not lines or not lines[0].strip():
        raise ConfigError(f"{path} holds no password on its first line", key="zenoh.auth.password_file")
    return lines[0].strip()


def apply_security(conf: zenoh.Config, tls: ZenohTlsConfig, auth: ZenohAuthConfig, *,
                   access: dict[str, Any] | None = None) -> None:
    """Insert TLS, user/password and access control into ``conf``. Files are checked here, so a missing
    certificate fails naming its key instead of as a Zenoh error at open."""
    t = "transport/link/tls/"
    if tls.root_ca_certificate is not None:
        conf.insert_json5(t + "root_ca_certificate",
                          json.dumps(_readable(tls.root_ca_certificate, "zenoh.tls.root_ca_certificate")))
    if tls.certificate is not None and tls.private_key is not None:
        cert = _readable(tls.certificate, "zenoh.tls.certificate")
        key = _readable(tls.private_key, "zenoh.tls.private_key")
        # one identity for both directions: a router listens for HMIs and may connect to a plant router
        for side in ("listen", "connect"):
            conf.insert_json5(f"{t}{side}_certificate", json.dumps(cert))
            conf.insert_json5(f"{t}{side}_private_key", json.dumps(key))
    conf.insert_json5(t + "enable_mtls", json.dumps(bool(tls.enable_mtls)))
    conf.insert_json5(t + "verify_name_on_connect", json.dumps(bool(tls.verify_name_on_connect)))
    u = "transport/auth/usrpwd/"
    password = read_password(auth)
    if auth.user is not None and password is not None:
        conf.insert_json5(u + "user", json.dumps(auth.user))
        conf.insert_json5(u + "password", json.dumps(password))
    if auth.dictionary_file is not None:
        conf.insert_json5(u + "dictionary_file",
                          json.dumps(_readable(auth.dictionary_file, "zenoh.auth.dictionary_file")))
    if access is not None:
        conf.insert_json5("access_control", json.dumps(access))


def session_config(mode: str, *, listen: Sequence[str] = (), connect: Sequence[str] = (),
                   multicast_scouting: bool = False, tls: ZenohTlsConfig | None = None,
                   auth: ZenohAuthConfig | None = None, access: dict[str, Any] | None = None) -> zenoh.Config:
    """A zenoh.Config that sets the network (and, if given, the security) explicitly."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    # a client never listens; a router/peer listens only where told (possibly nowhere)
    conf.insert_json5("listen/endpoints", json.dumps([] if mode == "client" else list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if mode != "client" and connect:
        # a daemon must come up even while the plant router is down; Zenoh keeps retrying in the background.
        # (A client cannot: its open fails at once if no router answers, which ApiError reports.)
        conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
    # no shared memory (issue 15, the soak): Zenoh 1.x sends messages over 3 kB to a peer on the same host
    # through a 16 MB pool it maps in each process at the first such message, and maps every local peer's
    # pool in turn - about 20 MB of the daemon's RSS, first in the first cycle, more as HMI clients come,
    # for messages (status, move list, path points) of a few kB that TCP on loopback carries in microseconds
    conf.insert_json5("transport/shared_memory/enabled", "false")
    if mode == "router" or not multicast_scouting:
        # the open otherwise waits ~0.5 s for scouting answers that cannot come (or do not matter to a router)
        conf.insert_json5("scouting/delay", "0")
    if tls is not None or auth is not None or access is not None:
        apply_security(conf, tls or ZenohTlsConfig(), auth or ZenohAuthConfig(), access=access)
    return conf


def role_members(cfg: ZenohConfig) -> RoleMembers:
    a = cfg.access
    return RoleMembers(daemons=tuple(a.daemons), operators=tuple(a.operators), viewers=tuple(a.viewers),
                       stoppers=tuple(a.stoppers))


def daemon_session_config(cfg: ZenohConfig, cell_id: str = "*") -> zenoh.Config:
    access = (access_control(role_members(cfg), prefix=cfg.prefix, cell_id=cell_id,
                             abort_anyone=cfg.mode == "router" and cfg.authenticated_listener())
              if cfg.access.enabled else None)
    return session_config(cfg.mode, listen=cfg.listen, connect=cfg.connect,
                          multicast_scouting=cfg.multicast_scouting, tls=cfg.tls, auth=cfg.auth, access=access)


def client_session_config(cfg: ZenohConfig, *, connect: Sequence[str] | None = None) -> zenoh.Config:
    """An HMI's session from a client profile (config/operator.toml, config/viewer.toml): mode client,
    the profile's ``connect`` (or the one given), its certificate and/or user name."""
    return session_config("client", connect=list(cfg.connect if connect is None else connect),
                          multicast_scouting=cfg.multicast_scouting, tls=cfg.tls, auth=cfg.auth)


async def open_session(conf: zenoh.Config, what: str) -> zenoh.Session:
    """Open a session off the event loop; failures become ApiError naming the endpoints."""
    try:
        return await asyncio.to_thread(zenoh.open, conf)
    except zenoh.ZError as exc:
        raise ApiError(f"cannot open the Zenoh session ({what}): {str(exc).split(' at ')[0]}") from exc


async def close_session(session: zenoh.Session) -> None:
    with contextlib.suppress(zenoh.ZError):
        await asyncio.to_thread(session.close)
