"""Stage 5: fitting lines and circles to seam points, and where neighbouring primitives meet. numpy.

- Lines: total least squares (principal axis), so the fit does not depend on the line's direction.
- Circles: Taubin's algebraic fit, then geometric Levenberg-Marquardt (:func:`levenberg_marquardt`). The
  thesis used Kasa's fit (thesis eqs. 3.9-3.17), which minimises ``sum (d^2 - r^2)^2`` and so shrinks the
  radius on short arcs (the squared residual weighs points inside the circle less); Taubin's normalisation
  removes that bias to first order and LM then minimises the true distances.
- Junctions: a corner is placed where the two fitted primitives intersect (nearest the data), never at a
  sample, as issue 2 asks; a tangent junction uses the tangent point.

All points are (M, 2) arrays in mm in the table plane.

The least-squares solver is our own small Levenberg-Marquardt in numpy, not ``scipy.optimize.least_squares``:
importing scipy.optimize costs 0.4 s of every ``smartweldd process`` run (issue 10), and these problems
(3 to ~250 parameters, well started) need nothing of MINPACK's. scipy.sparse is imported only for the joint
refinement of minutes of seam.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from scipy.sparse import csr_matrix

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Line2:
    """Infinite line through ``point`` along unit ``direction`` (oriented in travel direction)."""

    point: Array
    direction: Array

    def distance(self, P: Array) -> Array:
        d = P - self.point
        return np.asarray(np.abs(d[:, 0] * self.direction[1] - d[:, 1] * self.direction[0]))

    def project(self, p: Array) -> Array:
        return np.asarray(self.point + np.dot(p - self.point, self.direction) * self.direction)

    def tangent_at(self, p: Array) -> Array:
        return self.direction


@dataclass(frozen=True)
class Circle2:
    """Circle with ``center``, ``radius``; ``ccw`` is the travel sense along it (True: counter-clockwise)."""

    center: Array
    radius: float
    ccw: bool = True

    def distance(self, P: Array) -> Array:
        return np.asarray(np.abs(np.linalg.norm(P - self.center, axis=1) - self.radius))

    def project(self, p: Array) -> Array:
        d = p - self.center
        n = float(np.hypot(d[0], d[1]))
        if n < 1e-12:
            d, n = np.array([1.0, 0.0]), 1.0
        return np.asarray(self.center + d * (self.radius / n))

    def tangent_at(self, p: Array) -> Array:
        d = p - self.center
        d = d / max(float(np.hypot(d[0], d[1])), 1e-12)
        t = np.array([-d[1], d[0]])
        return t if self.ccw else -t


Primitive = Line2 | Circle2


# ------------------------------------------------------------------------------------------------------ lines
def fit_line_tls(P: Array) -> Line2:
    """Total-least-squares line; oriented from the first to the last point."""
    c = P.mean(axis=0)
    d = P - c
    cov = d.T @ d
    u = np.linalg.eigh(cov)[1][:, 1]
    if np.dot(P[-1] - P[0], u) < 0:
        u = -u
    return Line2(point=c, direction=u / np.linalg.norm(u))


# ---------------------------------------------------------------------------------------------------- circles
def fit_circle_kasa(P: Array) -> tuple[Array, float]:
    """Kasa's algebraic fit (the thesis's, eqs. 3.14-3.17). Biased low on short arcs; kept as the baseline."""
    A = np.column_stack([P[:, 0], P[:, 1], np.ones(len(P))])
    b = P[:, 0] ** 2 + P[:, 1] ** 2
    sol = np.linalg.lstsq(A, b, rcond=None)[0]
    c = sol[:2] / 2
    return c, float(np.sqrt(max(sol[2] + c @ c, 0.0)))


def fit_circle_taubin(P: Array) -> tuple[Array, float]:
    """Taubin's algebraic circle fit (SVD form, after Chernov, "Circular and linear regression", 2010)."""
    m = P.mean(axis=0)
    X, Y = P[:, 0] - m[0], P[:, 1] - m[1]
    Z = X * X + Y * Y
    zm = float(Z.mean())
    if zm <= 0:
        return m, 0.0
    z0 = (Z - zm) / (2.0 * np.sqrt(zm))
    _, _, vt = np.linalg.svd(np.column_stack([z0, X, Y]), full_matrices=False)
    a = vt[2].copy()
    a0 = a[0] / (2.0 * np.sqrt(zm))
    if abs(a0) < 1e-14:  # collinear points: infinite radius
        return m, float("inf")
    a3 = -zm * a0
    c = np.array([-a[1] / (2 * a0), -a[2] / (2 * a0)])
    r = float(np.sqrt(a[1] ** 2 + a[2] ** 2 - 4 * a0 * a3) / (2 * abs(a0)))
    return c + m, r


def refine_circle_lm(P: Array, center: Array, radius: float) -> tuple[Array, float]:
    """Geometric fit: minimise sum (|p - c| - r)^2 by Levenberg-Marquardt from an algebraic start."""
    def res(x: Array) -> Array:
        return np.asarray(np.hypot(P[:, 0] - x[0], P[:, 1] - x[1]) - x[2])

    def jac(x: Array) -> Array:
        dx, dy = P[:, 0] - x[0], P[:, 1] - x[1]
        d = np.maximum(np.hypot(dx, dy), 1e-12)
        return np.column_stack([-dx / d, -dy / d, -np.ones(len(P))])

    x = levenberg_marquardt(res, _dense_normal(res, jac), np.array([center[0], center[1], radius]))
    return x[:2].copy(), float(abs(x[2]))


def travel_is_ccw(P: Array, center: Array) -> bool:
    """The side the data actually went round the centre: sign of sum cross(p - c, dp)."""
    r = P[:-1] - center
    dp = np.diff(P, axis=0)
    return bool(np.sum(r[:, 0] * dp[:, 1] - r[:, 1] * dp[:, 0]) > 0)


def fit_circle(P: Array) -> Circle2:
    """Taubin + LM circle, with the travel sense taken from the data."""
    c, r = fit_circle_taubin(P)
    if np.isfinite(r) and r > 0:
        c, r = refine_circle_lm(P, c, r)
    return Circle2(center=c, radius=r, ccw=travel_is_ccw(P, c))


def fit_primitive(kind: str, P: Array) -> Primitive:
    return fit_line_tls(P) if kind == "line" else fit_circle(P)


# -------------------------------------------------------------------------------------------------- junctions
def _intersections(a: Primitive, b: Primitive) -> list[Array]:
    if isinstance(a, Line2) and isinstance(b, Line2):
        cr = a.direction[0] * b.direction[1] - a.direction[1] * b.direction[0]
        if abs(cr) < 1e-9:
            return []
        d = b.point - a.point
        s = (d[0] * b.direction[1] - d[1] * b.direction[0]) / cr
        return [a.point + s * a.direction]
    if isinstance(a, Circle2) and isinstance(b, Line2):
        return _intersections(b, a)
    if isinstance(a, Line2) and isinstance(b, Circle2):
        f = a.point - b.center
        pb = float(np.dot(f, a.direction))
        disc = pb * pb - (float(f @ f) - b.radius**2)
        if disc < 0:
            return []
        s = np.sqrt(disc)
        return [a.point + (-pb + s) * a.direction, a.point + (-pb - s) * a.direction]
    assert isinstance(a, Circle2) and isinstance(b, Circle2)
    d = b.center - a.center
    dist = float(np.hypot(d[0], d[1]))
    if dist < 1e-9 or dist > a.radius + b.radius or dist < abs(a.radius - b.radius):
        return []
    x = (dist**2 + a.radius**2 - b.radius**2) / (2 * dist)
    h = np.sqrt(max(a.radius**2 - x * x, 0.0))
    u = d / dist
    m = a.center + x * u
    n = np.array([-u[1], u[0]])
    return [m + h * n, m - h * n]


def junction_point(a: Primitive, b: Primitive, near: Array, *, max_shift_mm: float) -> Array:
    """Where segment a (fitted primitive) hands over to b, nearest the data junction ``near``.

    The intersection of the primitives when there is one within ``max_shift_mm`` of the data (corners, kinks,
    crossing primitives); otherwise, for nearly tangent primitives that miss each other by a little, the
    mid-point of their closest approach if that is near the data, else of the projections of ``near`` (along
    a tangent the data locate the junction better than the geometry does).
    """
    near = np.asarray(near, dtype=float)
    cands = _intersections(a, b)
    if cands:
        best = min(cands, key=lambda p: float(np.hypot(*(p - near))))
        if float(np.hypot(*(best - near))) <= max_shift_mm:
            return np.asarray(best)
    ca = _closest_approach(a, b, near)
    if float(np.hypot(*(ca - near))) <= max_shift_mm:
        return ca
    return np.asarray(0.5 * (a.project(near) + b.project(near)))


def _closest_approach(a: Primitive, b: Primitive, near: Array) -> Array:
    """Mid-point of the closest points of two primitives that do not meet (or meet far from the data)."""
    if isinstance(a, Line2) and isinstance(b, Line2):
        return 0.5 * (a.project(near) + b.project(near))
    if isinstance(a, Circle2) and isinstance(b, Circle2):
        d = b.center - a.center
        dist = float(np.hypot(d[0], d[1]))
        if dist < 1e-9:
            return 0.5 * (a.project(near) + b.project(near))
        u = d / dist
        pa = a.center + a.radius * u
        if dist < abs(a.radius - b.radius):  # one inside the other: closest on the same side
            s = 1.0 if a.radius > b.radius else -1.0
            pa = a.center + s * a.radius * u
        return 0.5 * (pa + b.project(pa))
    ln, ci = (a, b) if isinstance(a, Line2) else (b, a)
    assert isinstance(ln, Line2) and isinstance(ci, Circle2)
    foot = ln.project(ci.center)
    return 0.5 * (foot + ci.project(foot))


def turn_angle_rad(a: Primitive, b: Primitive, at: Array) -> float:
    """Signed tangent turn (rad, in (-pi, pi], + is a left turn) from a to b at point ``at``."""
    ta, tb = a.tangent_at(at), b.tangent_at(at)
    return float(np.arctan2(ta[0] * tb[1] - ta[1] * tb[0], ta @ tb))


# ------------------------------------------------------------------------------------------- joint refinement
def levenberg_marquardt(fun: Callable[[Array], Array], normal: Callable[[Array, Array], tuple[Array, Array]],
                        x0: Array, *, iters: int = 100, tol: float = 1e-10) -> Array:
    """Minimise ``|fun(x)|^2``: Levenberg-Marquardt steps ``(J^T J + lam diag(J^T J)) dx = -J^T r``.

    ``normal(x, r)`` returns ``(J^T J, J^T r)`` at ``x`` (dense (n, n) and (n,)), so the caller decides how
    the Jacobian is stored. Stops when a step lowers the cost by less than ``tol`` (relative) and moves no
    parameter by more than 1e-9, or when no damping lowers the cost any more.
    """
    x = np.asarray(x0, dtype=float).copy()
    r = fun(x)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(iters):
        A, g = normal(x, r)
        D = np.maximum(np.diag(A), 1e-12)
        while True:
            dx = np.linalg.solve(A + lam * np.diag(D), -g)
            x_new = x + dx
            r_new = fun(x_new)
            c_new = float(r_new @ r_new)
            if c_new <= cost or lam > 1e8:
                break
            lam *= 10.0
        if c_new > cost:
            break
        x, r = x_new, r_new
        done = cost - c_new <= tol * max(cost, 1.0) and float(np.max(np.abs(dx))) < 1e-9
        cost = c_new
        lam = max(lam / 10.0, 1e-9)
        if done:
            break
    return x


def _dense_normal(fun: Callable[[Array], Array],
                  jac: Callable[[Array], Array]) -> Callable[[Array, Array], tuple[Array, Array]]:
    def normal(x: Array, r: Array) -> tuple[Array, Array]:
        J = jac(x)
        return J.T @ J, J.T @ r
    return normal


#: joint fits with more parameters than this use a sparse Jacobian (trust-region, LSMR) instead of dense LM
DENSE_MAX_PARAMS = 60


@dataclass(frozen=True)
class Tangency:
    """Primitives ``a`` and ``b`` (block indices) must touch tangentially (a smooth junction)."""

    a: int
    b: int


class _Triplets:
    """A sparse Jacobian being built as COO triplets (rows, cols, values); a no-op when ``enabled`` is False."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.rows: list[Array] = []
        self.cols: list[Array] = []
        self.vals: list[Array] = []

    def put(self, rr: NDArray[np.int_] | int, cc: int, vv: Array | float) -> None:
        if not self.enabled:
            return
        rr_a = np.atleast_1d(np.asarray(rr))
        self.rows.append(rr_a)
        self.cols.append(np.full(rr_a.shape, cc))
        self.vals.append(np.broadcast_to(np.asarray(vv, dtype=float), rr_a.shape).copy())


@dataclass(frozen=True)
class _JointProblem:
    """The joint least-squares problem of :func:`refine_jointly`, parameters packed per primitive at ``offs``
    (line: theta, d with normal n = (-sin, cos), n.p = d; circle: cx, cy, r)."""

    points: list[Array]
    point_weights: list[Array]
    tangencies: list[Tangency]
    signs: list[float]     # per tangency: side of the centre / in- or external, fixed at the start
    is_line: list[bool]
    offs: Array
    weight: float

    @property
    def m(self) -> int:
        return sum(len(P) for P in self.points) + len(self.tangencies)

    def _point_rows(self, x: Array, r: Array, jt: _Triplets) -> int:
        row = 0
        for i, P in enumerate(self.points):
            o, k, w = self.offs[i], len(P), self.point_weights[i]
            idx = np.arange(row, row + k)
            if self.is_line[i]:
                th, d = x[o], x[o + 1]
                u = np.array([np.cos(th), np.sin(th)])
                nrm = np.array([-u[1], u[0]])
                r[row:row + k] = w * (P @ nrm - d)
                jt.put(idx, o, -w * (P @ u))
                jt.put(idx, o + 1, -w)
            else:
                dx, dy = P[:, 0] - x[o], P[:, 1] - x[o + 1]
                dist = np.maximum(np.hypot(dx, dy), 1e-12)
                r[row:row + k] = w * (dist - x[o + 2])
                jt.put(idx, o, -w * dx / dist)
                jt.put(idx, o + 1, -w * dy / dist)
                jt.put(idx, o + 2, -w)
            row += k
        return row

    def _line_circle_row(self, x: Array, row: int, ol: int, oc: int, s: float, r: Array, jt: _Triplets) -> None:
        wt = self.weight
        th, d = x[ol], x[ol + 1]
        u = np.array([np.cos(th), np.sin(th)])
        nrm = np.array([-u[1], u[0]])
        c = x[oc:oc + 2]
        r[row] = wt * (s * (nrm @ c - d) - x[oc + 2])
        jt.put(row, ol, wt * s * -(u @ c))
        jt.put(row, ol + 1, wt * -s)
        jt.put(row, oc, wt * s * nrm[0])
        jt.put(row, oc + 1, wt * s * nrm[1])
        jt.put(row, oc + 2, -wt)

    def _circle_circle_row(self, x: Array, row: int, oa: int, ob: int, s: float, r: Array,
                           jt: _Triplets) -> None:
        wt = self.weight
        dc = x[oa:oa + 2] - x[ob:ob + 2]
        D = max(float(np.hypot(dc[0], dc[1])), 1e-12)
        if s == 0.0:  # external: bending opposite ways (S-curve)
            r[row] = wt * (D - x[oa + 2] - x[ob + 2])
            jt.put(row, oa + 2, -wt)
            jt.put(row, ob + 2, -wt)
        else:
            r[row] = wt * (D - s * (x[oa + 2] - x[ob + 2]))
            jt.put(row, oa + 2, -wt * s)
            jt.put(row, ob + 2, wt * s)
        for j in range(2):
            jt.put(row, oa + j, wt * dc[j] / D)
            jt.put(row, ob + j, -wt * dc[j] / D)

    def fun_jac(self, x: Array, with_jac: bool = True) -> tuple[Array, Array, Array, Array]:
        """Residuals and the Jacobian as COO triplets (rows, cols, values): block-sparse by construction.

        ``with_jac=False``: the residuals only (empty triplets). The solver evaluates the residuals of every
        trial step but the Jacobian only where a step is accepted, and the triplets were 60 % of the cost.
        """
        r = np.empty(self.m)
        jt = _Triplets(with_jac)
        row = self._point_rows(x, r, jt)
        for tg, s in zip(self.tangencies, self.signs, strict=True):
            a, b = tg.a, tg.b
            oa, ob = int(self.offs[a]), int(self.offs[b])
            if self.is_line[a] and self.is_line[b]:
                r[row] = 0.0
            elif self.is_line[a] != self.is_line[b]:
                ol, oc = (oa, ob) if self.is_line[a] else (ob, oa)
                self._line_circle_row(x, row, ol, oc, s, r, jt)
            else:
                self._circle_circle_row(x, row, oa, ob, s, r, jt)
            row += 1
        if not with_jac:
            return r, np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), np.zeros(0)
        return r, np.concatenate(jt.rows), np.concatenate(jt.cols), np.concatenate(jt.vals)


def _pack(prims: list[Primitive]) -> tuple[list[float], Array]:
    offs = np.zeros(len(prims) + 1, dtype=int)
    x0: list[float] = []
    for i, p in enumerate(prims):
        if isinstance(p, Line2):
            th = float(np.arctan2(p.direction[1], p.direction[0]))
            nrm = np.array([-np.sin(th), np.cos(th)])
            x0 += [th, float(nrm @ p.point)]
        else:
            x0 += [float(p.center[0]), float(p.center[1]), float(p.radius)]
        offs[i + 1] = len(x0)
    return x0, offs


def _tangency_signs(prims: list[Primitive], tangencies: list[Tangency]) -> list[float]:
    """Which side of the line the centre lies, which tangency (internal / external): fixed at the start."""
    signs = []
    for tg in tangencies:
        pa, pb = prims[tg.a], prims[tg.b]
        if isinstance(pa, Line2) and isinstance(pb, Line2):
            signs.append(0.0)
        elif isinstance(pa, Circle2) and isinstance(pb, Circle2):
            signs.append(0.0 if pa.ccw != pb.ccw else float(np.sign(pa.radius - pb.radius) or 1.0))
        else:
            ln, ci = (pa, pb) if isinstance(pa, Line2) else (pb, pa)
            assert isinstance(ln, Line2) and isinstance(ci, Circle2)
            nrm = np.array([-ln.direction[1], ln.direction[0]])
            signs.append(float(np.sign(nrm @ (ci.center - ln.point)) or 1.0))
    return signs


def _unpack(xs: Array, prims: list[Primitive], offs: Array) -> list[Primitive]:
    out: list[Primitive] = []
    for i, p in enumerate(prims):
        o = offs[i]
        if isinstance(p, Line2):
            th, d = xs[o], xs[o + 1]
            u = np.array([np.cos(th), np.sin(th)])
            out.append(Line2(point=d * np.array([-u[1], u[0]]), direction=u))
        else:
            assert isinstance(p, Circle2)
            out.append(Circle2(center=xs[o:o + 2].copy(), radius=float(abs(xs[o + 2])), ccw=p.ccw))
    return out


def refine_jointly(points: list[Array], prims: list[Primitive], tangencies: list[Tangency],
                   *, weight: float = 50.0, point_weights: list[Array] | None = None) -> list[Primitive]:
    """Fit all primitives at once: point-to-primitive distances plus tangency at the smooth junctions.

    Independent fits of a line and the arc it runs into leave a kink of several degrees at a shaky operator's
    tangent junction (bench-public c001: 21 deg); fitting them together with the tangency as a (heavily
    weighted) residual shares the evidence of both sides, which is how the noise floor of independent fits is
    beaten (issue 2). Lines are (theta, d) with normal n = (-sin, cos): n.p = d; circles (cx, cy, r). Corners
    need no constraint: their position is the intersection of the refined primitives. ``point_weights``
    (per point, multiplying the residual) let a few trusted anchor points count like many path points.
    """
    if point_weights is None:
        point_weights = [np.ones(len(P)) for P in points]
    x0, offs = _pack(prims)
    prob = _JointProblem(points, point_weights, tangencies, _tangency_signs(prims, tangencies),
                         [isinstance(p, Line2) for p in prims], offs, weight)
    m, n_par = prob.m, len(x0)

    def jac_dense(x: Array) -> Array:
        _, rr, cc, vv = prob.fun_jac(x)
        J = np.zeros((m, n_par))
        np.add.at(J, (rr.astype(np.intp), cc.astype(np.intp)), vv)
        return J

    def sparse_normal(x: Array, r: Array) -> tuple[Array, Array]:
        from scipy.sparse import csr_matrix  # only for minutes of seam: its import costs 0.35 s

        _, rr, cc, vv = prob.fun_jac(x)
        J: csr_matrix = csr_matrix((vv, (rr, cc)), shape=(m, n_par))
        return (J.T @ J).toarray(), J.T @ r

    def residuals(x: Array) -> Array:
        return prob.fun_jac(x, with_jac=False)[0]

    if n_par <= DENSE_MAX_PARAMS:
        xs = levenberg_marquardt(residuals, _dense_normal(residuals, jac_dense), np.asarray(x0, dtype=float),
                                 iters=200)
    else:
        # many primitives (minutes of seam): the normal equations from the block-sparse Jacobian, so each
        # step costs O(points) plus a small (n x n) solve
        xs = levenberg_marquardt(residuals, sparse_normal, np.asarray(x0, dtype=float), iters=60)
    return _unpack(xs, prims, offs)
