"""The shipped config files load, document every key, and the validation names what is wrong."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from smartweldd.config import Config, load_config, parse_config
from smartweldd.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
CELL = REPO / "config" / "smartweldd.toml"
SIM = REPO / "config" / "sim.toml"


def test_cell_file_holds_exactly_the_defaults() -> None:
    # the cell PC file documents the defaults; if a default changes, the file must change with it
    assert load_config(CELL, environ={}) == Config()


def test_every_key_of_the_cell_file_has_a_comment() -> None:
    lines = CELL.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if re.match(r"^[a-z_0-9]+\s*=", line):
            above = lines[i - 1].strip() if i else ""
            assert above.startswith("#") or re.match(r"^[a-z_0-9]+\s*=", above), \
                f"smartweldd.toml line {i + 1}: {line.split('=')[0].strip()} has no comment"


def test_sim_file_stays_on_this_machine() -> None:
    cfg = load_config(SIM, environ={})
    assert cfg.sim.enabled and cfg.daemon.auto_confirm
    assert cfg.link.host == "127.0.0.1"
    assert cfg.zenoh.listen and all("127.0.0.1" in e for e in cfg.zenoh.listen)
    assert not cfg.zenoh.multicast_scouting and cfg.zenoh.connect == []
    assert cfg.daemon.pattern_file is not None
    assert cfg.daemon.cell_id != Config().daemon.cell_id
    assert not load_config(CELL, environ={}).daemon.auto_confirm  # only the sim confirms by itself


def test_unknown_key_is_rejected_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SIM.read_text() + "\n[daemon2]\nx = 1\n")
    with pytest.raises(ConfigError, match=r"unknown config key.*'daemon2'") as ei:
        load_config(bad, environ={})
    assert str(bad) in str(ei.value)
    text = SIM.read_text().replace("auto_confirm = true", "auto_confirm = true\nauto_confrim = true")
    bad.write_text(text)
    with pytest.raises(ConfigError, match=r"'daemon\.auto_confrim'"):
        load_config(bad, environ={})


def test_invalid_value_names_the_key() -> None:
    with pytest.raises(ConfigError, match=r"'daemon\.cell_id'"):
        parse_config({"daemon": {"cell_id": "cell/1"}}, environ={})
    with pytest.raises(ConfigError, match=r"'daemon\.shutdown_timeout_s'"):
        parse_config({"daemon": {"shutdown_timeout_s": -1}}, environ={})


def test_environment_overrides_the_file() -> None:
    env = {"SMARTWELDD__DAEMON__CELL_ID": "cell7", "SMARTWELDD__LINK__PEER_TIMEOUT_S": "3.5",
           "SMARTWELDD__DAEMON__AUTO_CONFIRM": "false", "PATH": "/usr/bin"}
    cfg = load_config(SIM, environ=env)
    assert cfg.daemon.cell_id == "cell7" and cfg.link.peer_timeout_s == 3.5 and not cfg.daemon.auto_confirm
    assert cfg.zenoh.listen == tomllib.loads(SIM.read_text())["zenoh"]["listen"]  # the rest is the file's
    with pytest.raises(ConfigError, match=r"daemon\.colour"):
        load_config(SIM, environ={"SMARTWELDD__DAEMON__COLOUR": "red"})


def test_auto_confirm_only_with_the_sim(tmp_path: Path) -> None:
    from smartweldd.daemon import check_config

    check_config(load_config(SIM, environ={}))
    # refused when the config is read (exit 2 naming the key); tests/test_security_config.py has the cases
    with pytest.raises(ConfigError, match=r"only with sim\.enabled.*'daemon\.auto_confirm'"):
        parse_config({"daemon": {"auto_confirm": True}}, environ={})


def test_run_refuses_an_unknown_key_with_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from smartweldd.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[daemon]\ncell_id = 'x'\nshutdown_timeout = 3\n")
    assert main(["run", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "unknown config key" in err and "daemon.shutdown_timeout" in err and str(bad) in err


def test_every_config_key_is_documented_in_the_cell_file() -> None:
    # a key only in the code is a setting an integrator cannot find; optional (None) keys appear commented out
    text = CELL.read_text(encoding="utf-8")
    missing = []
    def check(section: str, model: type) -> None:
        for key, field in model.model_fields.items():  # type: ignore[attr-defined]
            documented = re.search(rf"^\[{re.escape(section)}\](?:(?!^\[).)*^#? ?{key}\s*=", text, re.S | re.M)
            if documented:
                continue  # a key, or a nested table written inline (weave = {...})
            if isinstance(field.annotation, type) and hasattr(field.annotation, "model_fields"):
                check(f"{section}.{key}", field.annotation)  # a nested table of its own: [zenoh.tls]
            else:
                missing.append(f"{section}.{key}")

    for section, field in Config.model_fields.items():
        assert field.annotation is not None
        check(section, field.annotation)
    assert not missing, f"config/smartweldd.toml lacks {missing}"
