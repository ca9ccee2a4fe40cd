"""Crossed config values (each valid alone, contradicting together) are refused at load with exit 2 naming
every key; an environment override that is wrong names the variable; a bad data_dir stops ``run`` at once."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from smartweldd.cli import main
from smartweldd.config import parse_config, zenoh_endpoint_problem
from smartweldd.errors import EXIT_BAD_INPUT, ConfigError

SIX_MIN = [-180, -180, -225, -180, -180, -270]

#: (config mapping, keys the message must name): one row per crossed value of issue 15
CROSSED = [
    ({"workspace": {"x_mm": [900, 100]}}, ["workspace.x_mm"]),
    ({"workspace": {"z_mm": [5, 5]}}, ["workspace.z_mm"]),
    ({"workspace": {"weld_speed_min_mm_s": 20, "weld_speed_max_mm_s": 10}},
     ["workspace.weld_speed_min_mm_s", "workspace.weld_speed_max_mm_s"]),
    ({"link": {"heartbeat_s": 5.0, "peer_timeout_s": 1.0}}, ["link.heartbeat_s", "link.peer_timeout_s"]),
    ({"link": {"backoff_initial_s": 3.0, "backoff_max_s": 1.0}},
     ["link.backoff_initial_s", "link.backoff_max_s"]),
    ({"link": {"command_port": 12000, "stream_port": 12000}}, ["link.command_port", "link.stream_port"]),
    ({"robot": {"home_deg": [0, 0, 120, 0, 60, -180]}}, ["robot.home_deg", "robot.joint_max_deg"]),
    ({"robot": {"joint_speed_max_deg_s": [125, -125, 140, 200, 200, 200]}}, ["robot.joint_speed_max_deg_s"]),
    ({"robot": {"joint_min_deg": [*SIX_MIN[:5], 300]}}, ["robot.joint_min_deg", "robot.joint_max_deg"]),
    ({"daemon": {"mcap_flush_s": 1e9}}, ["daemon.mcap_flush_s"]),
    ({"zenoh": {"listen": ["garbage"]}}, ["zenoh.listen[0]"]),
    ({"zenoh": {"connect": ["tcp/127.0.0.1:99999"]}}, ["zenoh.connect[0]"]),
    ({"zenoh": {"listen": ["tcp/127.0.0.1:7447", "http/host:1"]}}, ["zenoh.listen[1]"]),
]


@pytest.mark.parametrize(("data", "keys"), CROSSED, ids=[k[0] for _, k in CROSSED])
def test_crossed_values_are_refused_naming_the_keys(data: dict, keys: list[str]) -> None:
    with pytest.raises(ConfigError) as ei:
        parse_config(data, source="cell.toml", environ={})
    msg = str(ei.value)
    assert ei.value.exit_code == EXIT_BAD_INPUT
    assert msg.startswith("cell.toml: ")
    for key in keys:
        assert key in msg, msg


def test_the_limits_of_the_checks_accept_sane_neighbours() -> None:
    # the boundary cases a real cell may use: equal weld speeds, heartbeat at half the timeout, J6 home
    # outside narrow J6 limits (program.py clamps it there)
    cfg = parse_config({"workspace": {"weld_speed_min_mm_s": 10, "weld_speed_max_mm_s": 10},
                        "link": {"heartbeat_s": 0.5, "peer_timeout_s": 1.0, "backoff_initial_s": 1.0,
                                 "backoff_max_s": 1.0},
                        "robot": {"joint_min_deg": [*SIX_MIN[:5], -90],
                                  "joint_max_deg": [180, 180, 85, 180, 180, 90]},
                        "zenoh": {"listen": ["tcp/[::1]:7447", "udp/0.0.0.0:7447", "unixsock-stream/tmp/z"],
                                  "connect": ["tcp/localhost:7447?iface=lo"],
                                  # udp/0.0.0.0 takes anyone: allowed only when said so (issue 12)
                                  "allow_insecure": True}}, environ={})
    assert cfg.link.heartbeat_s == 0.5


@pytest.mark.parametrize("ep", ["garbage", "tcp/", "tcp/host", "tcp/:7447", "tcp/host:port", "tcp/[::1:7447",
                                "foo/host:1"])
def test_zenoh_endpoint_problems(ep: str) -> None:
    assert zenoh_endpoint_problem(ep)


def test_environment_override_errors_name_the_variable() -> None:
    env = {"SMARTWELDD__LINK__PEER_TIMEOUT_S": "abc"}
    with pytest.raises(ConfigError, match=r"^environment variable SMARTWELDD__LINK__PEER_TIMEOUT_S: "
                                          r"invalid value.*'link\.peer_timeout_s'"):
        parse_config({}, source="cell.toml", environ=env)
    # a crossed pair where the variable set one side: the variable is blamed, not the file
    env = {"SMARTWELDD__LINK__HEARTBEAT_S": "3"}
    with pytest.raises(ConfigError, match=r"^environment variable SMARTWELDD__LINK__HEARTBEAT_S: "):
        parse_config({"link": {"peer_timeout_s": 2.0}}, source="cell.toml", environ=env)
    # the file's own mistake is still the file's
    with pytest.raises(ConfigError, match=r"^cell\.toml: "):
        parse_config({"link": {"peer_timeout_s": -1}}, source="cell.toml",
                     environ={"SMARTWELDD__DAEMON__CELL_ID": "c2"})


def test_overrides_do_not_write_into_the_callers_mapping() -> None:
    data = {"daemon": {"cell_id": "a"}}
    parse_config(data, environ={"SMARTWELDD__DAEMON__CELL_ID": "b"})
    assert data == {"daemon": {"cell_id": "a"}}


def _run_config(tmp_path: Path, data_dir: Path) -> Path:
    cfg = tmp_path / "cell.toml"
    cfg.write_text(f'[daemon]\ndata_dir = "{data_dir}"\n')
    return cfg


def test_run_refuses_a_data_dir_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "data"
    f.write_text("not a folder")
    assert main(["run", "--config", str(_run_config(tmp_path, f))]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "daemon.data_dir" in err[0] and "names a file" in err[0], err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_run_refuses_a_data_dir_that_is_not_writable(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(["run", "--config", str(_run_config(tmp_path, ro / "data"))]) == EXIT_BAD_INPUT
    finally:
        ro.chmod(0o700)
    err = capsys.readouterr().err
    assert "daemon.data_dir" in err and "not writable" in err, err


def test_run_refuses_a_data_dir_it_cannot_create(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # below a file: mkdir fails for root as well, so this runs everywhere
    f = tmp_path / "plain"
    f.write_text("")
    assert main(["run", "--config", str(_run_config(tmp_path, f / "data"))]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "daemon.data_dir" in err and "not writable" in err, err


def test_run_refuses_garbage_zenoh_endpoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "cell.toml"
    cfg.write_text(f'[daemon]\ndata_dir = "{tmp_path}"\n[zenoh]\nlisten = ["garbage"]\n')
    assert main(["run", "--config", str(cfg)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "zenoh.listen[0]" in err and "Traceback" not in err
