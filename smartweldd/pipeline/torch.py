"""Torch angles: a work and a travel angle per primitive, in the seam frame. Pure numpy.

The thesis held the torch vertical (tool z = base -z) and so does ``[torch] mode = "vertical"``. A real torch
is tipped: a fillet weld in a T-joint wants a work angle of about 45 deg, a lap joint 60-70 deg, and travel
angles of 5-15 deg push or drag are usual. The angles are expressed in the *seam frame* of each point:

- ``t`` the travel direction in the table plane, ``up`` base +z, ``n = up x t`` (the left of the travel);
- the torch axis ``a`` (unit, from the wire tip up the torch body; tool z is ``-a``) is
  ``a = -sin(push) t + cos(push) (sin(work) n + cos(work) up)``:
  ``work`` is the angle from vertical in the plane across the seam (AWS work angle measured from the
  normal), ``push`` the angle between ``a`` and that plane, positive when the body trails the tip (push),
  negative when it leads (drag).

The tool x axis keeps the torch *heading* of the vertical torch: it is the heading direction lifted out of
the table plane until it is perpendicular to ``a`` (:func:`tool_matrix`), so its projection on the table is
exactly the heading the extraction measures (:func:`smartweldd.pipeline.filtering.tool_path`), and the J6
winding, the heading planning and the pattern placement work unchanged. A copy rotated by rz about z turns
``t``, ``n`` and the heading by rz, so premultiplying the orientation by Rz (pattern.py) is the same torch on
the copy. For ``work = push = 0`` every function returns the vertical torch bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from smartweldd.config import TorchConfig
from smartweldd.kinematics import RobotModel, fk
from smartweldd.pipeline.robust import median
from smartweldd.pipeline.seam import Seam, tool_matrix_from_heading

Array = NDArray[np.float64]

#: samples farther than this from the fitted seam (mm) are not welding it (approach, a slip) and are not fitted
MAX_OFF_SEAM_MM = 3.0
#: spacing of the seam points samples are projected on (mm)
SEAM_STEP_MM = 0.25
#: a primitive keeps at least this many samples in its fit; on a short one the blend window shrinks to keep it
MIN_FIT_SAMPLES = 15
FK_CHUNK = 4096


def torch_axis(tangent_rad: Array | float, work_rad: Array | float, push_rad: Array | float) -> Array:
    """Unit torch axis (..., 3), tip to body, in the base frame, from the seam tangent and the two angles."""
    th = np.asarray(tangent_rad, dtype=float)
    w = np.asarray(work_rad, dtype=float)
    p = np.asarray(push_rad, dtype=float)
    th, w, p = np.broadcast_arrays(th, w, p)
    ct, st = np.cos(th), np.sin(th)
    cp, sp = np.cos(p), np.sin(p)
    cw, sw = np.cos(w), np.sin(w)
    # t = (ct, st, 0), n = (-st, ct, 0), up = (0, 0, 1)
    return np.stack([-sp * ct - cp * sw * st, -sp * st + cp * sw * ct, cp * cw], axis=-1)


def tool_matrix(heading_rad: Array | float, tangent_rad: Array | float, work_rad: Array | float,
                push_rad: Array | float) -> Array:
    """base_R_tool (..., 3, 3): tool z = -axis, tool x = the heading direction lifted perpendicular to the axis.

    Exactly :func:`tool_matrix_from_heading` where both angles are 0.
    """
    h = np.asarray(heading_rad, dtype=float)
    a = torch_axis(tangent_rad, work_rad, push_rad)
    h = np.broadcast_to(h, a.shape[:-1])
    hx = np.stack([np.cos(h), np.sin(h), np.zeros_like(h)], axis=-1)
    if np.any(a[..., 2] < 0.2):
        raise ValueError("torch axis within 12 deg of the table plane: work/travel angles too large")
    # lift hx along up until x . a = 0: x = hx - (hx . a / a_z) up, normalised
    x = hx.copy()
    x[..., 2] = -np.sum(hx * a, axis=-1) / a[..., 2]
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    z = -a
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=-1)
    vertical = (np.asarray(work_rad) == 0.0) & (np.asarray(push_rad) == 0.0)
    if np.any(vertical):
        R = np.where(np.broadcast_to(vertical, h.shape)[..., None, None], tool_matrix_from_heading(h), R)
    return np.asarray(R)


def angles_from_tool(R: Array, tangent_rad: Array) -> tuple[Array, Array]:
    """(work_rad, push_rad) of tool frames R (N, 3, 3) at travel directions ``tangent_rad`` (N,)."""
    a = -np.asarray(R)[..., :, 2]
    th = np.asarray(tangent_rad, dtype=float)
    t = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=-1)
    n = np.stack([-np.sin(th), np.cos(th), np.zeros_like(th)], axis=-1)
    work = np.arctan2(np.sum(a * n, axis=-1), a[..., 2])
    push = -np.arcsin(np.clip(np.sum(a * t, axis=-1), -1.0, 1.0))
    return np.asarray(work), np.asarray(push)


def nominal_rad(cfg: TorchConfig) -> tuple[float, float]:
    """(work_rad, push_rad) configured: the fixed angles, or the nominal a demonstrated fit snaps to."""
    push = math.radians(cfg.travel_angle_deg) * (1.0 if cfg.travel == "push" else -1.0)
    return math.radians(cfg.work_angle_deg), push


@dataclass(frozen=True)
class AngleFit:
    """One primitive's fit: the angles used, the raw medians (rad), their spread and the samples behind them."""

    work_rad: float
    push_rad: float
    raw_work_rad: float
    raw_push_rad: float
    spread_work_rad: float
    spread_push_rad: float
    samples: int
    snapped_work: bool
    snapped_push: bool


def _seam_points(seam: Seam) -> tuple[Array, Array, Array, Array]:
    """Dense points (M, 3), their segment index, fraction along it and arc length from its start (mm)."""
    pts, seg, frac, s_mm = [], [], [], []
    for i, sg in enumerate(seam.segments):
        k = max(2, math.ceil(sg.length_mm / SEAM_STEP_MM) + 1)
        f = np.linspace(0.0, 1.0, k)
        pts.append(sg.point_at(f))
        seg.append(np.full(k, i))
        frac.append(f)
        s_mm.append(f * sg.length_mm)
    return np.concatenate(pts), np.concatenate(seg), np.concatenate(frac), np.concatenate(s_mm)


def tool_frames(q_deg: Array, model: RobotModel) -> tuple[Array, Array]:
    """TCP (N, 3) mm and base_R_tool (N, 3, 3) of every sample (FK in chunks, as filtering.tool_path)."""
    q = np.atleast_2d(q_deg)
    pos = np.empty((len(q), 3))
    R = np.empty((len(q), 3, 3))
    for a in range(0, len(q), FK_CHUNK):
        T = fk(q[a:a + FK_CHUNK], model)
        pos[a:a + FK_CHUNK] = T[:, :3, 3]
        R[a:a + FK_CHUNK] = T[:, :3, :3]
    return pos, R


def fit_angles(seam: Seam, pos_mm: Array, R: Array, cfg: TorchConfig) -> list[AngleFit]:
    """Work and travel angle per primitive from the recorded tool frames, snapped to the nominal within
    ``cfg.snap_deg``.

    Every sample is projected on the nearest point of the fitted seam; samples off the seam, and those
    within ``cfg.blend_mm`` of a primitive's ends (where the operator stops, turns and changes the angle),
    are left out. The angle is the median over the rest: the wobble is slow (0.1-0.3 Hz) and a few-degree
    excursion moves a median far less than a mean. A fit within ``snap_deg`` of the nominal is the nominal:
    a person cannot hold an angle steadier than that, so a smaller difference is not a decision.
    """
    w_nom, p_nom = nominal_rad(cfg)
    snap = math.radians(cfg.snap_deg)
    # imported here: scipy.spatial costs 0.3-0.7 s of import, and only the demonstrated mode needs it
    # (issue 10: ``smartweldd process`` must start no slower than the thesis baseline)
    from scipy.spatial import cKDTree

    P, seg, frac, s_along = _seam_points(seam)
    d, j = cKDTree(P).query(np.asarray(pos_mm, dtype=float))
    on = d <= MAX_OFF_SEAM_MM
    fits = []
    for i, sg in enumerate(seam.segments):
        mine = on & (seg[j] == i)
        L = sg.length_mm
        blend = min(cfg.blend_mm, 0.3 * L)
        use = mine & (s_along[j] >= blend) & (s_along[j] <= L - blend)
        if np.count_nonzero(use) < MIN_FIT_SAMPLES:
            use = mine
        if not np.any(use):
            fits.append(AngleFit(w_nom, p_nom, w_nom, p_nom, 0.0, 0.0, 0, True, True))
            continue
        tan = sg.tangent_at(frac[j[use]])
        w, p = angles_from_tool(R[use], tan)
        wm, pm = median(w), median(p)
        sw = median(np.abs(w - wm)) * 1.4826
        spr = median(np.abs(p - pm)) * 1.4826
        snap_w, snap_p = abs(wm - w_nom) < snap, abs(pm - p_nom) < snap
        fits.append(AngleFit(w_nom if snap_w else wm, p_nom if snap_p else pm, wm, pm, sw, spr,
                             int(np.count_nonzero(use)), snap_w, snap_p))
    return fits


def with_angles(seam: Seam, angles: list[tuple[float, float]]) -> Seam:
    """The seam with (work_rad, push_rad) set on every segment."""
    if len(angles) != len(seam.segments):
        raise ValueError(f"{len(angles)} angle pairs for {len(seam.segments)} segments")
    segs = tuple(replace(s, work_rad=float(w), push_rad=float(p))
                 for s, (w, p) in zip(seam.segments, angles, strict=True))
    return replace(seam, segments=segs)


def torch_for_seam(seam: Seam, q_deg: Array, cfg: TorchConfig,
                   model: RobotModel) -> tuple[Seam, list[AngleFit] | None]:
    """The seam with the torch angles of ``cfg.mode``: unchanged (vertical), the nominal on every segment
    (fixed) or fitted per primitive from the recording's joints (demonstrated); the fits for the latter."""
    if cfg.mode == "vertical":
        return seam, None
    if cfg.mode == "fixed":
        return with_angles(seam, [nominal_rad(cfg)] * len(seam.segments)), None
    pos, R = tool_frames(q_deg, model)
    fits = fit_angles(seam, pos, R, cfg)
    return with_angles(seam, [(f.work_rad, f.push_rad) for f in fits]), fits


def torch_summary(seam: Seam, cfg: TorchConfig, fits: list[AngleFit] | None) -> dict[str, object]:
    """The move list's ``torch`` entry: the mode and each segment's angles (deg), with the raw fits."""
    segs: list[dict[str, object]] = []
    for i, s in enumerate(seam.segments):
        e: dict[str, object] = {"segment": i, "work_deg": round(math.degrees(s.work_rad), 2),
                                "travel_deg": round(abs(math.degrees(s.push_rad)), 2),
                                "travel": "push" if s.push_rad >= 0 else "drag"}
        if fits is not None:
            f = fits[i]
            e.update({"fit_work_deg": round(math.degrees(f.raw_work_rad), 2),
                      "fit_push_deg": round(math.degrees(f.raw_push_rad), 2),
                      "spread_deg": round(math.degrees(max(f.spread_work_rad, f.spread_push_rad)), 2),
                      "samples": f.samples, "snapped": [f.snapped_work, f.snapped_push]})
        segs.append(e)
    return {"mode": cfg.mode, "segments": segs}
