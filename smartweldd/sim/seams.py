"""Seam geometry for the demonstration simulator: planar primitives in the truth.json format. Pure numpy.

A primitive is a dict exactly as in ``../shared/bench-public/*/truth.json``::

    {"type": "line", "p0": [x, y], "p1": [x, y]}
    {"type": "arc", "center": [x, y], "radius": r, "a0": start angle (rad), "sweep": signed (rad, + ccw)}

listed in the order the operator travels. Closed seams are built as polygons whose vertices may carry
fillets (rounded rectangle, slot, polygon, L-shape, small-feature shape, kinked polygon) or as a turtle path
closed by a polygon (S-curve, "wp2"); open seams are turtle paths. Every family is checked before it is
accepted: no self-intersection, lines >= 10 mm, arcs of r >= 8 mm sweeping >= 40 deg, and every junction is
either smooth (tangent), a kink (8-25 deg) or a sharp corner (30-150 deg), the three kinds the bench-public
README defines.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Prim = dict[str, Any]

FAMILIES = ("rounded_rect", "slot", "wp2", "wp3", "polygon", "lshape", "open", "kinks")

MIN_LINE_MM = 10.0
MIN_RADIUS_MM = 8.0
MIN_ARC_SWEEP_DEG = 40.0
KINK_DEG = (8.0, 25.0)
SHARP_DEG = (30.0, 150.0)


# ------------------------------------------------------------------------------------------ primitive helpers
def line(p0: Array, p1: Array) -> Prim:
    return {"type": "line", "p0": [float(p0[0]), float(p0[1])], "p1": [float(p1[0]), float(p1[1])]}


def arc(center: Array, radius: float, a0: float, sweep: float) -> Prim:
    return {"type": "arc", "center": [float(center[0]), float(center[1])], "radius": float(radius),
            "a0": float(a0), "sweep": float(sweep)}


def prim_length(p: Prim) -> float:
    if p["type"] == "line":
        return float(math.dist(p["p0"], p["p1"]))
    return abs(p["radius"] * p["sweep"])


def prim_points(p: Prim, u: Array) -> Array:
    """Points (N, 2) at fractions u in [0, 1] along a primitive."""
    u = np.asarray(u, dtype=float)
    if p["type"] == "line":
        a, b = np.asarray(p["p0"]), np.asarray(p["p1"])
        return a[None] + u[:, None] * (b - a)[None]
    ang = p["a0"] + u * p["sweep"]
    c = np.asarray(p["center"])
    return c[None] + p["radius"] * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def prim_tangent(p: Prim, u: Array) -> Array:
    """Travel direction angles (rad, not wrapped) at fractions u."""
    u = np.asarray(u, dtype=float)
    if p["type"] == "line":
        d = np.subtract(p["p1"], p["p0"])
        return np.full(u.shape, math.atan2(d[1], d[0]))
    return p["a0"] + u * p["sweep"] + math.copysign(math.pi / 2, p["sweep"])


def prim_start(p: Prim) -> Array:
    return prim_points(p, np.array([0.0]))[0]


def prim_end(p: Prim) -> Array:
    return prim_points(p, np.array([1.0]))[0]


def reverse_prim(p: Prim) -> Prim:
    if p["type"] == "line":
        return {"type": "line", "p0": list(p["p1"]), "p1": list(p["p0"])}
    return arc(np.asarray(p["center"]), p["radius"], p["a0"] + p["sweep"], -p["sweep"])


def reverse_prims(prims: list[Prim]) -> list[Prim]:
    return [reverse_prim(p) for p in reversed(prims)]


def wrap_pi(a: float | Array) -> Any:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def junction_turns_deg(prims: list[Prim], closed: bool) -> list[float]:
    """Signed tangent turn (deg, + left) at each junction: after prim i (closed: the last one closes)."""
    n = len(prims)
    m = n if closed else n - 1
    out = []
    for i in range(m):
        a = float(prim_tangent(prims[i], np.array([1.0]))[0])
        b = float(prim_tangent(prims[(i + 1) % n], np.array([0.0]))[0])
        out.append(math.degrees(float(wrap_pi(b - a))))
    return out


def transform_prims(prims: list[Prim], theta: float, shift: Array) -> list[Prim]:
    """Rotate by theta (rad, ccw) about the origin, then translate by shift (2,)."""
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    out = []
    for p in prims:
        if p["type"] == "line":
            out.append(line(R @ np.asarray(p["p0"]) + shift, R @ np.asarray(p["p1"]) + shift))
        else:
            out.append(arc(R @ np.asarray(p["center"]) + shift, p["radius"], p["a0"] + theta, p["sweep"]))
    return out


def sample_prims(prims: list[Prim], step_mm: float = 1.0) -> Array:
    pts = []
    for p in prims:
        k = max(2, math.ceil(prim_length(p) / step_mm) + 1)
        pts.append(prim_points(p, np.linspace(0.0, 1.0, k)))
    return np.concatenate(pts)


# ------------------------------------------------------------------------------------------ construction
def polygon_with_fillets(vertices: Array, radii: list[float]) -> list[Prim] | None:
    """Closed seam along a polygon (vertices (n, 2) in travel order) with a fillet of radius r_i at vertex i.

    Returns the primitives starting at vertex 0 (or at the end of its fillet), or None when a fillet does not
    fit. Zero-length lines are dropped and fillets that meet are merged into one arc (the slot's semicircles).
    """
    V = np.asarray(vertices, dtype=float)
    n = len(V)
    enter: list[Array] = []  # where the path arrives at vertex i (start of its fillet)
    leave: list[Array] = []
    arcs: list[Prim | None] = []
    for i in range(n):
        d_in = V[i] - V[i - 1]
        d_out = V[(i + 1) % n] - V[i]
        li, lo = float(np.linalg.norm(d_in)), float(np.linalg.norm(d_out))
        u_in, u_out = d_in / li, d_out / lo
        turn = math.atan2(u_in[0] * u_out[1] - u_in[1] * u_out[0], float(u_in @ u_out))
        r = radii[i]
        if r <= 0 or abs(turn) < 1e-9:
            enter.append(V[i].copy())
            leave.append(V[i].copy())
            arcs.append(None)
            continue
        td = r * math.tan(abs(turn) / 2)
        if td > min(li, lo) / 2 + 1e-9:
            return None
        t1, t2 = V[i] - u_in * td, V[i] + u_out * td
        normal = np.array([-u_in[1], u_in[0]]) * math.copysign(1.0, turn)
        c = t1 + normal * r
        a0 = math.atan2(t1[1] - c[1], t1[0] - c[0])
        enter.append(t1)
        leave.append(t2)
        arcs.append(arc(c, r, a0, turn))
    prims: list[Prim] = []
    for i in range(n):
        a = arcs[i]
        if a is not None:
            prims.append(a)
        j = (i + 1) % n
        if np.linalg.norm(enter[j] - leave[i]) > 1e-6:
            prims.append(line(leave[i], enter[j]))
    return merge_arcs(prims, closed=True)


def merge_arcs(prims: list[Prim], closed: bool) -> list[Prim]:
    """Join consecutive arcs on the same circle (same center and radius, same turning sense)."""
    out: list[Prim] = []
    for p in prims:
        if out and p["type"] == "arc" and out[-1]["type"] == "arc" and _same_circle(out[-1], p):
            q = out[-1]
            out[-1] = arc(np.asarray(q["center"]), q["radius"], q["a0"], q["sweep"] + p["sweep"])
        else:
            out.append(p)
    if closed and len(out) > 1 and out[0]["type"] == "arc" and out[-1]["type"] == "arc" \
            and _same_circle(out[-1], out[0]):
        q = out.pop()
        out[0] = arc(np.asarray(q["center"]), q["radius"], q["a0"], q["sweep"] + out[0]["sweep"])
    return out


def _same_circle(a: Prim, b: Prim) -> bool:
    return (math.dist(a["center"], b["center"]) < 1e-6 and abs(a["radius"] - b["radius"]) < 1e-6
            and a["sweep"] * b["sweep"] > 0)


class Turtle:
    """An open path built by lines, tangent arcs and sharp turns from a start point and heading."""

    def __init__(self, start: Array, heading: float) -> None:
        self.p = np.asarray(start, dtype=float)
        self.h = heading
        self.prims: list[Prim] = []

    def line(self, length: float) -> None:
        q = self.p + length * np.array([math.cos(self.h), math.sin(self.h)])
        self.prims.append(line(self.p, q))
        self.p = q

    def arc(self, radius: float, sweep: float) -> None:
        side = math.copysign(1.0, sweep)
        c = self.p + side * radius * np.array([-math.sin(self.h), math.cos(self.h)])
        a0 = math.atan2(self.p[1] - c[1], self.p[0] - c[0])
        self.prims.append(arc(c, radius, a0, sweep))
        self.p = c + radius * np.array([math.cos(a0 + sweep), math.sin(a0 + sweep)])
        self.h += sweep

    def turn(self, angle: float) -> None:
        self.h += angle


def rotate_start(prims: list[Prim], k: int) -> list[Prim]:
    k %= len(prims)
    return prims[k:] + prims[:k]


def split_line_start(prims: list[Prim], i: int, frac: float) -> list[Prim]:
    """Closed seam restarted inside line i at fraction frac: that line becomes two prims, last and first."""
    p = prims[i]
    m = prim_points(p, np.array([frac]))[0]
    first, second = line(np.asarray(p["p0"]), m), line(m, np.asarray(p["p1"]))
    return [second, *prims[i + 1:], *prims[:i], first]


# ------------------------------------------------------------------------------------------ validation
def signed_area(prims: list[Prim]) -> float:
    P = sample_prims(prims, 0.5)
    x, y = P[:, 0], P[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _cross2(u: Array, v: Array) -> Array:
    return np.asarray(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0])


def _self_intersects(prims: list[Prim], closed: bool) -> bool:
    P = sample_prims(prims, 2.0)
    if closed:
        P = np.vstack([P, P[:1]])
    a, b = P[:-1], P[1:]
    n = len(a)
    d = b - a
    # segments i < j - 1 intersect when the end points of each straddle the other (neighbours skipped)
    i, j = np.triu_indices(n, k=2)
    if closed:
        keep = ~((i == 0) & (j == n - 1))
        i, j = i[keep], j[keep]
    c1 = _cross2(d[i], a[j] - a[i])
    c2 = _cross2(d[i], b[j] - a[i])
    c3 = _cross2(d[j], a[i] - a[j])
    c4 = _cross2(d[j], b[i] - a[j])
    return bool(np.any((c1 * c2 < 0) & (c3 * c4 < 0)))


def valid_seam(prims: list[Prim], closed: bool, *, allow_kinks: bool = False) -> bool:
    for p in prims:
        if p["type"] == "line" and prim_length(p) < MIN_LINE_MM - 1e-9:
            return False
        # an arc must read as an arc: r >= 8 mm, >= 10 mm long and sweeping >= 40 deg (bench-public arcs sweep
        # 53-180 deg); a 6 mm fillet of 19 deg is a kink under any operator's wander
        if p["type"] == "arc" and (p["radius"] < MIN_RADIUS_MM or prim_length(p) < MIN_LINE_MM
                                   or abs(p["sweep"]) < math.radians(MIN_ARC_SWEEP_DEG)):
            return False
    for t in junction_turns_deg(prims, closed):
        a = abs(t)
        smooth = a < 1e-3
        kink = KINK_DEG[0] <= a <= KINK_DEG[1]
        sharp = SHARP_DEG[0] <= a <= SHARP_DEG[1]
        if not (smooth or sharp or (allow_kinks and kink)):
            return False
    return not _self_intersects(prims, closed)


# ------------------------------------------------------------------------------------------ families
def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _rounded_rect(rng: np.random.Generator) -> list[Prim] | None:
    w, h = _u(rng, 80, 160), _u(rng, 60, 120)
    V = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
    rmax = min(w, h) / 2.2
    radii = [(_u(rng, 12, rmax) if rng.random() < 0.6 else 0.0) for _ in range(4)]
    if all(r == 0 for r in radii):
        radii[int(rng.integers(4))] = _u(rng, 12, rmax)
    return polygon_with_fillets(V, radii)


def _slot(rng: np.random.Generator) -> list[Prim] | None:
    r, ls = _u(rng, 12, 30), _u(rng, 50, 140)
    V = np.array([[0, 0], [ls + 2 * r, 0], [ls + 2 * r, 2 * r], [0, 2 * r]])
    return polygon_with_fillets(V, [r] * 4)


def _convex(rng: np.random.Generator, n: int, rx: float, ry: float) -> Array:
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    return np.stack([rx * np.cos(ang), ry * np.sin(ang)], axis=1)


def _polygon(rng: np.random.Generator) -> list[Prim] | None:
    n = int(rng.integers(3, 7))
    V = _convex(rng, n, _u(rng, 40, 90), _u(rng, 35, 80))
    return polygon_with_fillets(V, [0.0] * n)


def _lshape(rng: np.random.Generator) -> list[Prim] | None:
    w, h = _u(rng, 90, 170), _u(rng, 80, 150)
    cw_, ch = _u(rng, 0.3, 0.7) * w, _u(rng, 0.3, 0.7) * h
    V = np.array([[0, 0], [w, 0], [w, h - ch], [w - cw_, h - ch], [w - cw_, h], [0, h]])
    return polygon_with_fillets(V, [0.0] * 6)


def _wp3(rng: np.random.Generator) -> list[Prim] | None:
    """Small features: a convex polygon with a small notch (short lines) and small and larger fillets."""
    n = int(rng.integers(4, 6))
    V = _convex(rng, n, _u(rng, 55, 85), _u(rng, 45, 75))
    k = int(rng.integers(n))
    a, b = V[k], V[(k + 1) % n]
    d = b - a
    L = float(np.linalg.norm(d))
    u, nrm = d / L, np.array([d[1], -d[0]]) / L  # nrm points outward for a ccw polygon
    dmag = _u(rng, 20, 30)
    depth = dmag * (1 if rng.random() < 0.5 else -1)
    s0 = _u(rng, 0.25, 0.45) * L
    wdt = _u(rng, 20, 32)
    notch = [a + u * s0, a + u * s0 + nrm * depth, a + u * (s0 + wdt) + nrm * depth, a + u * (s0 + wdt)]
    W = np.vstack([V[:k + 1], notch, V[k + 1:]])
    radii = [0.0] * len(W)
    # always a small fillet (r 8-12) on a notch vertex and a larger one on a polygon vertex (bench-public
    # c003: r 13 and r 48); make_shape retries when they do not fit
    radii[k + 1 + int(rng.integers(1, 3))] = _u(rng, 8.0, min(12.0, 0.45 * min(dmag, wdt)))
    others = [j for j in range(len(W)) if not (k + 1 <= j <= k + 4)]
    radii[others[int(rng.integers(len(others)))]] = _u(rng, 15, 45)
    return polygon_with_fillets(W, radii)


def _kinks(rng: np.random.Generator) -> list[Prim] | None:
    """A polygon with 8-25 deg kinks: some sides get a vertex pushed outward in their middle."""
    n = int(rng.integers(3, 6))
    V = _convex(rng, n, _u(rng, 55, 90), _u(rng, 45, 80))
    out = []
    pushed = []
    for i in range(n):
        a, b = V[i], V[(i + 1) % n]
        out.append(a)
        pushed.append(False)
        d = b - a
        L = float(np.linalg.norm(d))
        if L > 40 and rng.random() < 0.7:
            kink = math.radians(_u(rng, KINK_DEG[0] + 1.0, KINK_DEG[1] - 1.0))
            h = math.tan(kink / 2) * L / 2  # the turn at the pushed vertex is exactly the kink
            out.append(a + d * 0.5 + np.array([d[1], -d[0]]) / L * h)
            pushed.append(True)
    W = np.asarray(out)
    # a few fillets on the polygon's own (sharp) vertices, never on a kink
    radii = [(_u(rng, 10, 25) if (not k and rng.random() < 0.25) else 0.0) for k in pushed]
    return polygon_with_fillets(W, radii)


def _wp2(rng: np.random.Generator) -> list[Prim] | None:
    """S-curve polygon: two tangent arcs bending opposite ways, a tangent line, closed by sharp corners."""
    t = Turtle(np.zeros(2), 0.0)
    sw = math.radians(_u(rng, 40, 80))
    r1, r2 = _u(rng, 18, 40), _u(rng, 18, 40)
    t.arc(r1, sw)
    t.arc(r2, -sw)
    t.line(_u(rng, 15, 40))
    # close with 3-4 sharp corners turning left (the S runs ccw around the shape)
    pts = [t.p.copy()]
    h = t.h
    k = int(rng.integers(3, 5))
    for _ in range(k - 1):
        h += math.radians(_u(rng, 50, 100))
        pts.append(pts[-1] + _u(rng, 30, 80) * np.array([math.cos(h), math.sin(h)]))
    prims = list(t.prims)
    for a, b in itertools.pairwise(pts):
        prims.append(line(a, b))
    prims.append(line(pts[-1], np.zeros(2)))
    if signed_area(prims) <= 0:
        return None
    return prims


def _open(rng: np.random.Generator) -> list[Prim] | None:
    t = Turtle(np.zeros(2), 0.0)
    t.line(_u(rng, 25, 80))
    for _ in range(int(rng.integers(1, 3))):
        r = rng.random()
        sgn = 1 if rng.random() < 0.5 else -1
        if r < 0.5:
            t.arc(_u(rng, 15, 50), sgn * math.radians(_u(rng, 40, 150)))
        elif r < 0.8:
            t.turn(sgn * math.radians(_u(rng, 35, 110)))
        else:
            t.turn(sgn * math.radians(_u(rng, 10, 23)))
        t.line(_u(rng, 20, 80))
    return t.prims


_BUILDERS = {"rounded_rect": _rounded_rect, "slot": _slot, "wp2": _wp2, "wp3": _wp3, "polygon": _polygon,
             "lshape": _lshape, "open": _open, "kinks": _kinks}


def make_shape(family: str, rng: np.random.Generator) -> tuple[list[Prim], bool]:
    """A valid seam of ``family`` in a local frame, ccw for closed seams: (prims, closed)."""
    if family not in _BUILDERS:
        raise ValueError(f"unknown seam family {family!r}; known: {', '.join(FAMILIES)}")
    closed = family != "open"
    for _ in range(200):
        prims = _BUILDERS[family](rng)
        if prims is None:
            continue
        if closed and signed_area(prims) < 0:
            prims = reverse_prims(prims)
        if valid_seam(prims, closed, allow_kinks=family in ("kinks", "open")):
            return prims, closed
    raise RuntimeError(f"could not build a valid {family} seam")  # pragma: no cover
