"""The pictures of a demonstration and its program, as PNG files (matplotlib, Agg backend).

These are the three plots the thesis GUI shows after processing (thesis Ch. 3.2, Fig. 3.6): the recorded
TCP path against the filtered one, the parameterised trajectory coloured by move type (MoveL blue, MoveJ red,
MoveC green; a MoveC is drawn as the circle through its start, via and end point, which is what the controller
will weld, not as a chord), and the program on every workpiece of the pattern. Two more show what the thesis
could not: the travel speed over time with the dwell (what the weld speed excludes) shaded, and J6 over the
whole program against its limits, from the feasibility simulation, because J6 running out of range cost the
thesis 25-40 % of its failed executions.

matplotlib is the optional extra ``plot``; it is imported only when a picture is drawn, so importing this
module (and the daemon) works without it. :func:`geometry` and the data classes are plain numpy.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import Config
from smartweldd.errors import MissingDependencyError
from smartweldd.kinematics import DEFAULT_MODEL, RobotModel, matrix_from_quat
from smartweldd.movelist import MoveList
from smartweldd.pipeline.feasibility import check_program
from smartweldd.pipeline.interpolate import MovePath, move_paths

Array = NDArray[np.float64]

#: move colours as in the thesis (Fig. 3.6): MoveL blue, MoveJ red, MoveC green; saturated so a test (and a
#: person) can tell them apart from the grey/black of the recorded path
COLORS = {"MoveL": "#0040ff", "MoveJ": "#e00000", "MoveC": "#00a000"}
RAW_COLOR = "#9a9a9a"
FILTERED_COLOR = "#000000"
DWELL_COLOR = "#ffb000"

#: the PNG files written for one demonstration, in this order: suffix -> title
PICTURES = {
    "path": "recorded vs filtered TCP path",
    "trajectory": "parameterised trajectory (workpiece 1)",
    "workpieces": "program on every workpiece",
    "speed": "TCP speed and dwell",
    "j6": "J6 over the program",
}


@dataclass(frozen=True)
class PlotData:
    """Everything the pictures can show; each part may be missing (then its picture says so or is skipped).

    Arrays: ``t_s`` (N,), ``tcp_raw_mm``/``tcp_filtered_mm`` (N, 3), ``speed_mm_s`` (N,), ``moving_mask`` (N,)
    bool (False = dwell). ``joint_deg`` (K, 6) is the simulated joint trajectory of the program with
    ``move_index`` (K,) the move each sample belongs to; ``joint_limits_deg`` (6, 2).
    """

    title: str
    movelist: MoveList | None = None
    t_s: Array | None = None
    tcp_raw_mm: Array | None = None
    tcp_filtered_mm: Array | None = None
    speed_mm_s: Array | None = None
    moving_mask: NDArray[np.bool_] | None = None
    joint_deg: Array | None = None
    move_index: NDArray[np.int64] | None = None
    joint_limits_deg: Array | None = None
    model: RobotModel = DEFAULT_MODEL

    def pictures(self) -> list[str]:
        """The picture names (keys of PICTURES) this data can fill."""
        names = []
        if self.tcp_raw_mm is not None or self.tcp_filtered_mm is not None:
            names.append("path")
        if self.movelist is not None:
            names += ["trajectory", "workpieces"]
        if self.t_s is not None and self.speed_mm_s is not None:
            names.append("speed")
        if self.joint_deg is not None:
            names.append("j6")
        return names


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (no display on a cell PC); a clear error when not installed."""
    try:
        import matplotlib
    except ImportError as exc:
        raise MissingDependencyError(
            "plotting needs matplotlib, the optional extra 'plot': pip install 'smartweldd[plot]'") from exc
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


# ----------------------------------------------------------------------------------------------- the pictures
def _no_data(ax: Any, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this file", ha="center", va="center", transform=ax.transAxes)
    ax.set_axis_off()


def _draw_path(ax: Any, d: PlotData) -> None:
    if d.tcp_raw_mm is None and d.tcp_filtered_mm is None:
        _no_data(ax, "recorded path")
        return
    if d.tcp_raw_mm is not None:
        ax.plot(d.tcp_raw_mm[:, 0], d.tcp_raw_mm[:, 1], color=RAW_COLOR, lw=2.5, label="recorded")
    if d.tcp_filtered_mm is not None:
        f = d.tcp_filtered_mm
        ax.plot(f[:, 0], f[:, 1], color=FILTERED_COLOR, lw=0.9, label="filtered")
    first = d.tcp_raw_mm if d.tcp_raw_mm is not None else d.tcp_filtered_mm
    assert first is not None
    ax.plot(*first[0, :2], marker="o", color=FILTERED_COLOR, ms=5, ls="none", label="start")
    _xy_axes(ax, PICTURES["path"])


def _xy_axes(ax: Any, title: str) -> None:
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (mm, base)")
    ax.set_ylabel("y (mm, base)")
    ax.set_title(title)
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=7)


def _draw_moves(ax: Any, paths: list[MovePath], title: str, *, label_workpieces: bool,
                movelist: MoveList | None = None) -> None:
    seen: set[str] = set()
    # a weld process (smartweldd.pipeline.weld): weld moves with the arc off (stitch gaps) drawn dotted, and
    # every arc start marked; without one, every weld move is drawn as a weld
    welding = movelist is not None and isinstance(movelist.extras.get("weld"), dict)
    prev_arc = False
    for p in paths:
        arc = bool(movelist.moves[p.index].extras.get("arc", False)) if welding and movelist else True
        if welding and p.kind != "MoveJ" and p.role == "weld" and not arc:
            xy = p.points_mm[:, :2]
            lab = "arc off (gap)" if "gap" not in seen else None
            seen.add("gap")
            ax.plot(xy[:, 0], xy[:, 1], color="0.55", lw=1.0, ls=":", label=lab)
            prev_arc = False
            continue
        if welding and arc and not prev_arc:
            lab = "arc start" if "arcstart" not in seen else None
            seen.add("arcstart")
            ax.plot(*p.points_mm[0, :2], marker="^", color="tab:red", ms=6, ls="none", zorder=5, label=lab)
        prev_arc = arc if welding else False
        xy = p.points_mm[:, :2]
        label = p.kind if p.kind not in seen else None
        seen.add(p.kind)
        if p.kind == "MoveJ":
            if p.index == 0:
                # the first MoveJ comes from home, far away: added as a bare artist it does not count for
                # the autoscaling, so the seam fills the picture and the dashed line leaving the frame
                # still says where it comes from
                from matplotlib.lines import Line2D

                ax.add_artist(Line2D(xy[:, 0], xy[:, 1], color=COLORS["MoveJ"], lw=1.0, ls="--"))
            else:
                ax.plot(xy[:, 0], xy[:, 1], color=COLORS["MoveJ"], lw=1.0, ls="--")
            ax.plot(xy[-1, 0], xy[-1, 1], color=COLORS["MoveJ"], marker="o", ms=6, ls="none", zorder=4,
                    label=label)
        else:
            lw = 2.2 if p.role == "weld" else 1.0
            ax.plot(xy[:, 0], xy[:, 1], color=COLORS[p.kind], lw=lw, label=label)
    if label_workpieces:
        first_weld: dict[int, Array] = {}
        for p in paths:
            if p.role == "weld" and p.workpiece not in first_weld:
                first_weld[p.workpiece] = p.points_mm[0]
        for wp, pt in first_weld.items():
            ax.annotate(f"W{wp}", pt[:2], xytext=(6, 6), textcoords="offset points", fontsize=9,
                        weight="bold")
    _xy_axes(ax, title)


def _draw_speed(ax: Any, d: PlotData) -> None:
    if d.t_s is None or d.speed_mm_s is None:
        _no_data(ax, "speed")
        return
    t, v = d.t_s, d.speed_mm_s
    if d.moving_mask is not None:
        dwell = ~np.asarray(d.moving_mask, dtype=bool)
        # shade each dwell run [t_start, t_end]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], dwell.astype(int), [0]])))
        for k, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
            ax.axvspan(t[a], t[min(b, len(t) - 1)], color=DWELL_COLOR, alpha=0.35, lw=0,
                       label="dwell" if k == 0 else None)
    ax.plot(t, v, color=COLORS["MoveL"], lw=0.8, label="TCP speed")
    if d.movelist is not None:
        ax.axhline(d.movelist.speed_mm_s, color=COLORS["MoveJ"], lw=1.0, ls="--",
                   label=f"weld speed {d.movelist.speed_mm_s:.2f} mm/s")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (mm/s)")
    ax.set_title(PICTURES["speed"])
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=7)


def _draw_j6(ax: Any, d: PlotData) -> None:
    if d.joint_deg is None:
        _no_data(ax, "joint trajectory")
        return
    j6 = d.joint_deg[:, 5]
    if d.move_index is not None and len(d.move_index) == len(j6):
        # x = move number plus the fraction of the way through that move, so ticks read "move i"
        mi = np.asarray(d.move_index, dtype=float)
        x = mi.copy()
        for k in np.unique(d.move_index):
            sel = np.flatnonzero(d.move_index == k)
            x[sel] = k + (np.arange(1, len(sel) + 1) / len(sel))
        ax.set_xlabel("move (fraction through each move)")
    else:
        x = np.arange(len(j6), dtype=float)
        ax.set_xlabel("sample")
    ax.plot(x, j6, color=COLORS["MoveL"], lw=1.2, label="J6")
    if d.movelist is not None and d.move_index is not None:
        # where each workpiece starts, so a J6 excursion can be pinned on a copy (rotated copies shift J6)
        starts: dict[int, int] = {}
        for i, m in enumerate(d.movelist.moves):
            starts.setdefault(m.workpiece, i)
        for wp, i in starts.items():
            ax.axvline(i, color="#555555", lw=0.6, ls=":")
            ax.annotate(f"W{wp}", (i, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                        textcoords="offset points", fontsize=8)
    if d.joint_limits_deg is not None:
        lo, hi = d.joint_limits_deg[5]
        ax.axhline(lo, color=COLORS["MoveJ"], lw=1.0, ls="--", label=f"limits {lo:.0f} / {hi:.0f} deg")
        ax.axhline(hi, color=COLORS["MoveJ"], lw=1.0, ls="--")
        margin = float(min(j6.min() - lo, hi - j6.max()))
        ax.set_title(f"{PICTURES['j6']} (margin {margin:.1f} deg)")
    else:
        ax.set_title(PICTURES["j6"])
    ax.set_ylabel("J6 (deg)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=7)


def _draw_torch(ax: Any, ml: MoveList | None, workpiece: int | None) -> None:
    """A tipped torch (smartweldd.pipeline.torch): at every weld target, the torch body's lean seen from
    above, 10 mm per 45 deg of tilt; nothing for the vertical torch."""
    if ml is None or "torch" not in ml.extras:
        return
    label: str | None = "torch lean (10 mm = 45 deg)"  # on the first line only
    for m in ml.moves:
        if m.role != "weld" or m.kind == "MoveJ" or (workpiece is not None and m.workpiece != workpiece):
            continue
        a = -matrix_from_quat(np.asarray(m.target.quat_wxyz))[:, 2]  # tip to body
        lean = a[:2] * (10.0 / math.sin(math.radians(45.0)))
        x, y = m.target.pos_mm[0], m.target.pos_mm[1]
        ax.plot([x, x + lean[0]], [y, y + lean[1]], color="tab:purple", lw=1.2, label=label)
        label = None
    ax.legend(loc="best", fontsize=7)


def _draw(name: str, ax: Any, d: PlotData, paths: list[MovePath] | None) -> None:
    if name == "path":
        _draw_path(ax, d)
    elif name in ("trajectory", "workpieces"):
        if paths is None:
            _no_data(ax, "move list")
            return
        if name == "trajectory":
            first = paths[0].workpiece if paths else 1
            own = [p for p in paths if p.workpiece == first]
            _draw_moves(ax, own, PICTURES[name], label_workpieces=False, movelist=d.movelist)
            _draw_torch(ax, d.movelist, first)
        else:
            _draw_moves(ax, paths, PICTURES[name], label_workpieces=True, movelist=d.movelist)
            _draw_torch(ax, d.movelist, None)
    elif name == "speed":
        _draw_speed(ax, d)
    elif name == "j6":
        _draw_j6(ax, d)
    else:
        raise ValueError(f"unknown picture {name!r}")


def write_plots(d: PlotData, out_dir: str | Path, stem: str, *, dpi: int = 110) -> list[Path]:
    """One PNG per picture the data fills, ``<out_dir>/<stem>.<picture>.png``; returns the paths written."""
    plt = pyplot()
    out_dir = Path(out_dir)
    paths = move_paths(d.movelist, d.model) if d.movelist is not None else None
    written = []
    for name in d.pictures():
        fig, ax = plt.subplots(figsize=(7, 5.5) if name not in ("speed", "j6") else (8, 4))
        try:
            _draw(name, ax, d, paths)
            fig.suptitle(d.title, fontsize=8)
            fig.tight_layout()
            target = out_dir / f"{stem}.{name}.png"
            fig.savefig(target, dpi=dpi)
            written.append(target)
        finally:
            plt.close(fig)
    return written


def write_sheet(d: PlotData, out_path: str | Path, *, dpi: int = 100) -> Path:
    """All the pictures the data fills on one sheet (``smartweldd plot -o``)."""
    plt = pyplot()
    names = d.pictures()
    if not names:
        raise ValueError("nothing to draw")
    paths = move_paths(d.movelist, d.model) if d.movelist is not None else None
    cols = 2 if len(names) > 1 else 1
    rows = (len(names) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(7 * cols, 5 * rows), squeeze=False)
    try:
        for ax, name in zip(axes.flat, names, strict=False):
            _draw(name, ax, d, paths)
        for ax in list(axes.flat)[len(names):]:
            ax.set_axis_off()
        fig.suptitle(d.title, fontsize=10)
        fig.tight_layout()
        out = Path(out_path)
        fig.savefig(out, dpi=dpi)
    finally:
        plt.close(fig)
    return out


# ------------------------------------------------------------------------------------------- gathering data
def joint_trace(movelist: MoveList, cfg: Config) -> tuple[Array, NDArray[np.int64]]:
    """The simulated joint trajectory of the program (feasibility check) and the move of each sample.

    Drawn even for an infeasible program: that is when the J6 picture matters most.
    """
    report = check_program(movelist, cfg, cfg.robot.model())
    return report.joint_trajectory_deg, report.move_index


def plot_data_for_movelist(movelist: MoveList | None, cfg: Config, title: str,
                           diagnostics: Mapping[str, Any] | None = None,
                           raw_tcp_mm: Array | None = None) -> PlotData:
    """A move list (or None) plus, when known, the extraction diagnostics of its demonstration
    (``Seam.diagnostics``: t_s, tcp_raw_mm, tcp_filtered_mm, speed_mm_s, moving_mask)."""
    q, mi = joint_trace(movelist, cfg) if movelist is not None else (None, None)
    diag = dict(diagnostics or {})

    def arr(key: str, dtype: type = float) -> Any:
        v = diag.get(key)
        return None if v is None else np.asarray(v, dtype=dtype)

    raw = arr("tcp_raw_mm")
    if raw is None and raw_tcp_mm is not None and len(raw_tcp_mm):
        raw = np.asarray(raw_tcp_mm, dtype=float)
    model = cfg.robot.model()
    return PlotData(title=title, movelist=movelist, t_s=arr("t_s"), tcp_raw_mm=raw,
                    tcp_filtered_mm=arr("tcp_filtered_mm"), speed_mm_s=arr("speed_mm_s"),
                    moving_mask=arr("moving_mask", bool), joint_deg=q, move_index=mi,
                    joint_limits_deg=model.limits_deg, model=model)


def plot_data_for_demo(path: str | Path, *, config_path: str | Path | None = None,
                       config: Config | None = None) -> PlotData:
    """The pictures' data from a demonstration MCAP: the recorded move list and diagnostics.

    When the file holds no diagnostics (processing failed, or a recovered file cut short before it), the
    extraction is re-run on the recorded samples with the recorded parameters, so the path and the speed
    can still be seen; when that fails too, the raw TCP path alone is drawn.
    """
    from smartweldd.diagnostics.demofile import demo_config, open_demo

    demo = open_demo(path)
    cfg = config if config is not None else demo_config(demo, config_path)
    ml = MoveList.from_dict(demo.movelist, source=f"{path} /demo/movelist") if demo.movelist else None
    diag = demo.diagnostics
    if not (diag and "tcp_filtered_mm" in diag) and len(demo.t_s) > 1:
        from smartweldd.errors import SmartweldError
        from smartweldd.pipeline.extract import extract_seam

        try:
            diag = extract_seam(demo.recording(), cfg.pipeline, cfg.robot.model()).diagnostics
        except SmartweldError:
            diag = None
    title = f"{Path(path).name}  demo {demo.demo_id}" + ("  (partial)" if demo.partial else "")
    return plot_data_for_movelist(ml, cfg, title, diag, raw_tcp_mm=demo.tcp_mm)


def write_demo_plots(mcap_path: str | Path, *, config: Config | None = None) -> list[Path]:
    """Write the pictures of a demonstration next to its MCAP file (``<demo>.path.png`` ...); the paths.

    The daemon calls this after processing (off the event loop: it takes about a second). ``config`` defaults
    to the one recorded in the file. Raises MissingDependencyError (exit 2) when matplotlib is not installed.
    """
    p = Path(mcap_path)
    pyplot()  # fail before any work when matplotlib is missing
    data = plot_data_for_demo(p, config=config)
    return write_plots(data, p.parent, stem_of(p))


def stem_of(path: Path) -> str:
    """``demo.mcap`` / ``demo.mcap.part`` / ``ml.json`` -> ``demo`` / ``demo`` / ``ml``: the PNGs' prefix."""
    name = path.name
    for suffix in (".mcap.part", ".mcap", ".json", ".csv"):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return path.stem
