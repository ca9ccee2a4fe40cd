"""systemd/smartweldd.service passes `systemd-analyze verify` with no output, and keeps its promises."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
UNIT = REPO / "systemd" / "smartweldd.service"


def _verify(unit: Path) -> subprocess.CompletedProcess[str]:
    cmd = ["systemd-analyze", "verify", str(unit)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def _settings() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in UNIT.read_text(encoding="utf-8").splitlines():
        m = re.match(r"^([A-Za-z]+)=(.*)$", line)
        if m:
            out.setdefault(m.group(1), []).append(m.group(2))
    return out


def test_unit_settings() -> None:
    s = _settings()
    assert s["Type"] == ["notify"] and s["Restart"] == ["on-failure"]
    assert s["StateDirectory"] == ["smartweldd"] and s["DynamicUser"] == ["yes"]
    assert s["WatchdogSec"] and s["ProtectSystem"] == ["strict"]
    for key in ("NoNewPrivileges", "PrivateTmp", "ProtectHome", "PrivateDevices", "RestrictNamespaces"):
        assert s[key] == ["yes"], key
    families = s["RestrictAddressFamilies"][0].split()
    assert {"AF_UNIX", "AF_INET", "AF_INET6"} <= set(families)
    assert s["ExecStart"][0].split()[1:3] == ["run", "--config"]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_is_silent(tmp_path: Path) -> None:
    # verify fails when the ExecStart binary is missing, so check a copy that points at a binary that exists
    # here (the venv's interpreter); everything else is the shipped unit, byte for byte
    exe = Path(sys.executable).resolve()
    text = UNIT.read_text(encoding="utf-8")
    text = re.sub(r"^ExecStart=\S+", f"ExecStart={exe} -m smartweldd", text, count=1, flags=re.M)
    copy = tmp_path / "smartweldd.service"
    copy.write_text(text, encoding="utf-8")
    proc = _verify(copy)
    output = (proc.stdout + proc.stderr).strip()
    assert proc.returncode == 0 and output == "", f"systemd-analyze verify said:\n{output}"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_verify_catches_a_mistake(tmp_path: Path) -> None:
    # the check above is worth something only if verify complains about a broken unit
    exe = Path(sys.executable).resolve()
    text = re.sub(r"^ExecStart=\S+", f"ExecStart={exe}", UNIT.read_text(), count=1, flags=re.M)
    copy = tmp_path / "smartweldd.service"
    copy.write_text(text.replace("ProtectHome=yes", "ProtectHome=yes\nProtectHomee=yes"))
    proc = _verify(copy)
    assert "ProtectHomee" in proc.stdout + proc.stderr
