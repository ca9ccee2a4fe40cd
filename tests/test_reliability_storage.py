"""data_dir under pressure (issue 15): no new recording without room (the HMI says why, over real TCP and
Zenoh), and the retention policy removes the oldest demonstrations first, whole."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from simcell import sim_config, status_is

from smartweldd.adapters.storage import apply_retention, demos, room_problem
from smartweldd.adapters.zenoh_api import ClientEvent, ZenohClient
from smartweldd.api.models import Status
from smartweldd.commands.demo_cycle import sim_cell
from smartweldd.config import Config

DAY = 86400.0
SIM_TOML = Path(__file__).resolve().parents[1] / "config" / "sim.toml"


def _cfg(tmp_path: Path, **daemon: object) -> Config:
    return sim_config(tmp_path, auto_confirm=False, **daemon)


def _mcap_files(folder: Path) -> list[Path]:
    return list(folder.glob("*.mcap*"))


def _demo(folder: Path, demo_id: str, mb: float, age_days: float, now: float, extra: tuple[str, ...] = ()) -> None:
    for name in (f"{demo_id}.mcap", *(f"{demo_id}{e}" for e in extra)):
        p = folder / name
        p.write_bytes(b"\0" * int(mb * 1e6))
        os.utime(p, (now - age_days * DAY, now - age_days * DAY))


def test_retention_removes_the_oldest_whole_demonstrations_first(tmp_path: Path) -> None:
    now = 1.8e9
    _demo(tmp_path, "d1", 1.0, 5, now, extra=("_path.png",))
    _demo(tmp_path, "d1-r1", 1.0, 4, now)  # a reprocess is its own demonstration
    _demo(tmp_path, "d2", 1.0, 3, now, extra=("_path.png",))
    _demo(tmp_path, "d3", 1.0, 1, now)
    (tmp_path / "d4.mcap.part").write_bytes(b"\0" * 3_000_000)  # being written: never touched
    assert [d.demo_id for d in demos(tmp_path)] == ["d1", "d1-r1", "d2", "d3"]
    # 6 MB of finished files, cap 3.5 MB: d1 (2 MB) then d1-r1 (1 MB) go
    assert apply_retention(tmp_path, 3.5, 0, now=now) == ["d1", "d1-r1"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d2.mcap", "d2_path.png", "d3.mcap", "d4.mcap.part"]
    # age: d2 is 3 days old, the cap 2 days; but the HMI is showing it, so it stays
    assert apply_retention(tmp_path, 0, 2, keep={"d2"}, now=now) == []
    assert apply_retention(tmp_path, 0, 2, now=now) == ["d2"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d3.mcap", "d4.mcap.part"]
    assert apply_retention(tmp_path, 0, 0, now=now) == []  # no caps: nothing goes


def test_room_problem_names_full_and_unusable_folders(tmp_path: Path) -> None:
    assert room_problem(tmp_path, 0) is None
    free_mb = shutil.disk_usage(tmp_path).free / 1e6
    msg = room_problem(tmp_path, free_mb * 10 + 1)
    assert msg is not None and msg.startswith("disk full") and "daemon.min_free_mb" in msg
    f = tmp_path / "file"
    f.write_text("")
    assert "cannot" in (room_problem(f, 0) or "")


def _refused(ev: ClientEvent) -> bool:
    st = ev.payload
    return isinstance(st, Status) and st.last_error is not None and "disk full" in st.last_error.reason


async def test_with_the_disk_full_no_recording_starts_and_the_hmi_says_why(tmp_path: Path) -> None:
    free_mb = shutil.disk_usage(tmp_path).free / 1e6
    cfg = _cfg(tmp_path, min_free_mb=free_mb * 10 + 1)  # more than the disk has: "full"
    async with sim_cell(cfg, data_dir=str(tmp_path), autostart=False) as (sim, daemon), \
            ZenohClient([daemon.cfg.zenoh.listen[0]], cell_id=daemon.cell_id, timeout_s=10.0) as hmi:
        await hmi.wait_for(status_is("idle"))
        sim.start_scenario()  # the operator: up (lead-through), down (record) ... refused
        ev = await hmi.wait_for(_refused, timeout_s=20.0)
        assert isinstance(ev.payload, Status) and ev.payload.state == "lead_through"
        assert ev.payload.last_error is not None and "daemon.min_free_mb" in ev.payload.last_error.reason
        assert daemon.metrics.samples_recorded == 0
    assert not _mcap_files(tmp_path)
