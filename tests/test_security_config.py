"""Safe defaults in the config (issue 12): no unauthenticated listener off loopback without
``zenoh.allow_insecure``, ``auto_confirm`` only with the sim on loopback, each an exit-2 error naming the key;
and the shipped role profiles load."""

from __future__ import annotations

from pathlib import Path

import pytest

from smartweldd.api.access import RoleMembers, access_control
from smartweldd.cli import main
from smartweldd.config import Config, endpoint_is_local, load_config, parse_config
from smartweldd.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
MTLS = {"root_ca_certificate": "ca.pem", "certificate": "d.pem", "private_key": "d.key", "enable_mtls": True}


def test_the_default_listener_is_loopback() -> None:
    assert Config().zenoh.listen == ["tcp/127.0.0.1:7447"] and Config().zenoh.insecure_listeners() == []


@pytest.mark.parametrize("endpoint", ["tcp/0.0.0.0:7447", "tcp/192.168.1.20:7447", "tcp/[::]:7447",
                                      "tls/0.0.0.0:7447", "tcp/cellpc.local:7447", "udp/10.0.0.1:7447"])
def test_an_unauthenticated_listener_off_loopback_is_refused(endpoint: str) -> None:
    with pytest.raises(ConfigError, match=r"off loopback.*allow_insecure.*'zenoh\.listen'") as ei:
        parse_config({"zenoh": {"listen": [endpoint]}}, environ={})
    assert ei.value.exit_code == 2 and endpoint in str(ei.value)


def test_mutual_tls_or_a_password_dictionary_or_allow_insecure_makes_it_acceptable() -> None:
    cfg = parse_config({"zenoh": {"listen": ["tls/0.0.0.0:7447"], "tls": MTLS}}, environ={})
    assert cfg.zenoh.authenticated_listener()
    cfg = parse_config({"zenoh": {"listen": ["tcp/0.0.0.0:7447"], "auth": {"dictionary_file": "u.txt"}}},
                       environ={})
    assert cfg.zenoh.authenticated_listener()
    cfg = parse_config({"zenoh": {"listen": ["tcp/0.0.0.0:7447"], "allow_insecure": True}}, environ={})
    assert cfg.zenoh.insecure_listeners() == ["tcp/0.0.0.0:7447"]  # allowed, and warned at start
    # TLS without client certificates encrypts but does not authenticate
    with pytest.raises(ConfigError, match=r"zenoh\.listen"):
        parse_config({"zenoh": {"listen": ["tls/0.0.0.0:7447"],
                                "tls": {**MTLS, "enable_mtls": False}}}, environ={})
    # mTLS does not cover a plain tcp listener beside it
    with pytest.raises(ConfigError, match=r"tcp/0\.0\.0\.0:7448"):
        parse_config({"zenoh": {"listen": ["tls/0.0.0.0:7447", "tcp/0.0.0.0:7448"], "tls": MTLS}}, environ={})


def test_loopback_and_local_endpoints() -> None:
    for e in ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447", "tls/127.0.0.2:1#iface=lo",
              "unixsock-stream//run/smartweldd.sock"]:
        assert endpoint_is_local(e), e
    for e in ["tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/10.1.2.3:7447", "tcp/hmi:7447"]:
        assert not endpoint_is_local(e), e


@pytest.mark.parametrize("data", [
    {"daemon": {"auto_confirm": True}},  # no sim at all
    {"daemon": {"auto_confirm": True}, "sim": {"enabled": True}},  # the sim flag, but a real controller
    {"daemon": {"auto_confirm": True}, "sim": {"enabled": True}, "link": {"host": "10.0.0.5"}},
    {"daemon": {"auto_confirm": True}, "sim": {"enabled": False}, "link": {"host": "127.0.0.1"}},
])
def test_auto_confirm_only_with_the_sim_on_loopback(data: dict[str, dict[str, object]]) -> None:
    with pytest.raises(ConfigError, match=r"'daemon\.auto_confirm'") as ei:
        parse_config(data, environ={})
    assert ei.value.exit_code == 2


def test_auto_confirm_cannot_be_smuggled_in_by_the_environment() -> None:
    # issue 12: both flags could be set by environment variables whatever link.host was
    env = {"SMARTWELDD__DAEMON__AUTO_CONFIRM": "true", "SMARTWELDD__SIM__ENABLED": "true"}
    with pytest.raises(ConfigError, match="auto_confirm"):
        load_config(REPO / "config" / "smartweldd.toml", environ=env)
    cfg = load_config(REPO / "config" / "sim.toml", environ={})
    assert cfg.daemon.auto_confirm and cfg.sim.enabled and cfg.link.host == "127.0.0.1"  # make run


def test_run_exits_2_naming_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "open.toml"
    bad.write_text('[zenoh]\nlisten = ["tcp/0.0.0.0:7447"]\n')
    assert main(["run", "--config", str(bad)]) == 2
    assert "zenoh.listen" in capsys.readouterr().err


@pytest.mark.parametrize("profile", ["daemon.toml", "operator.toml", "viewer.toml"])
def test_the_role_profiles_load(profile: str) -> None:
    cfg = load_config(REPO / "config" / profile, environ={})
    if profile == "daemon.toml":
        assert cfg.zenoh.access.enabled and cfg.zenoh.authenticated_listener()
        assert cfg.zenoh.listen[0].startswith("tls/") and cfg.zenoh.tls.enable_mtls
        assert not cfg.daemon.auto_confirm
    else:
        assert cfg.zenoh.mode == "client" and cfg.zenoh.connect and cfg.zenoh.tls.certificate is not None


def test_the_rules_give_each_role_exactly_its_keys() -> None:
    acl = access_control(RoleMembers(daemons=("d",), operators=("op",), viewers=("v",)), prefix="smartweld",
                         cell_id="cell1")
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    rules = {r["id"]: r for r in acl["rules"]}
    policies = {p["id"]: p for p in acl["policies"]}
    assert "operate_commands" in policies["operator_policy"]["rules"]
    assert "operate_commands" not in policies["viewer_policy"]["rules"]
    assert set(rules["operate_commands"]["key_exprs"]) == {
        f"smartweld/cell1/cmd/{c}" for c in ("execute", "home", "discard", "reprocess", "set_pattern")}
    # nobody but the daemon may put or declare a queryable or a token
    for pid, pol in policies.items():
        for rid in pol["rules"]:
            if pid != "daemon_policy":
                assert "ingress" not in rules[rid]["flows"] or not (
                    {"put", "declare_queryable", "liveliness_token"} & set(rules[rid]["messages"])), (pid, rid)
    # abort: every listed identity; with abort_anyone every authenticated session (an empty subject)
    assert {"d", "op", "v"} <= set(next(s for s in acl["subjects"] if s["id"] == "authenticated_cn")
                                   ["cert_common_names"])
    anyone = access_control(RoleMembers(), prefix="smartweld", abort_anyone=True)
    assert {"id": "authenticated_any"} in anyone["subjects"]
