"""Closed-form inverse kinematics for arms shaped like ours: every branch, exactly.

Structure required (checked by :func:`supports_closed_form`): joints 1-3 intersect at the shoulder s,
joints 5-6 intersect at the wrist centre F (so they do not move F), joint 4 between them. Then, for a
target X_BG = (R, p) (Murray, Li & Sastry 1994, sec. 3.3, Paden-Kahan subproblems):

1. F* = R p_GF + p. |F* - s| = |E4(a4) F0 - s| fixes a4 (a cos + b sin = c; up to 2 roots).
2. With R_d = R R_M^T = R_s R4 R5 R6 and R_s (F1 - s) = F* - s, the wrist solves
   R5 R6 b = a with a = R4^T (F1 - s), b = R_d^T (F* - s): subproblem 2 (up to 2 roots).
3. R_s = R_d R6^T R5^T R4^T; R1 R2 omega3 = R_s omega3 is subproblem 2 again, and a3 follows from
   subproblem 1. Up to 2 x 2 x 2 = 8 branches; angles are wrapped into the joint limits.
"""

from __future__ import annotations

import math

import numpy as np

from edgegrasp.arm.spec import ArmSpec

_TOL = 1e-10
_I3 = np.eye(3)
_EMPTY = np.zeros((0, 6))
_EMPTY.setflags(write=False)


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross is slow on tiny vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def supports_closed_form(spec: ArmSpec) -> bool:
    """True when joints 1-3 meet in one point, joints 5-6 meet at F, and paired axes are not parallel."""
    w, q = spec.omega, spec.q_points_m

    def on_axis(j: int, point: np.ndarray) -> bool:
        return bool(np.linalg.norm(np.cross(w[j], point - q[j])) < 1e-12)

    shoulder = q[0]
    return bool(
        on_axis(1, shoulder)
        and on_axis(2, shoulder)
        and on_axis(4, spec.p_BF_home_m)
        and on_axis(5, spec.p_BF_home_m)
        and np.linalg.norm(np.cross(w[0], w[1])) > 1e-6
        and np.linalg.norm(np.cross(w[4], w[5])) > 1e-6
        and np.linalg.norm(np.cross(w[3], spec.p_BF_home_m - q[3])) > 1e-9
    )


Vec = tuple[float, float, float]


def _dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _rot_t(w: Vec, angle: float, v: Vec) -> Vec:
    """exp([w] angle)^T v = exp(-[w] angle) v (Rodrigues on a vector: v c - (w x v) s + w (w.v)(1 - c))."""
    c, s = math.cos(angle), math.sin(angle)
    k = (1.0 - c) * _dot(w, v)
    wv = _cross(w, v)
    return (v[0] * c - wv[0] * s + w[0] * k, v[1] * c - wv[1] * s + w[1] * k, v[2] * c - wv[2] * s + w[2] * k)


def _subproblem1(w: Vec, p: Vec, q: Vec) -> float:
    """Angle t with exp([w] t) p = q (components along w ignored); 0 when p or q lies on the axis."""
    wp, wq = _dot(w, p), _dot(w, q)
    pp = (p[0] - w[0] * wp, p[1] - w[1] * wp, p[2] - w[2] * wp)
    qq = (q[0] - w[0] * wq, q[1] - w[1] * wq, q[2] - w[2] * wq)
    if _dot(pp, pp) < _TOL * _TOL or _dot(qq, qq) < _TOL * _TOL:  # |pp| or |qq| below _TOL
        return 0.0
    return math.atan2(_dot(w, _cross(pp, qq)), _dot(pp, qq))


def _subproblem2(w1: Vec, w2: Vec, p: Vec, q: Vec) -> list[tuple[float, float]]:
    """All (t1, t2) with exp([w1] t1) exp([w2] t2) p = q, axes through the origin, not parallel."""
    c12 = _dot(w1, w2)
    den = c12 * c12 - 1.0
    w2p, w1q = _dot(w2, p), _dot(w1, q)
    alpha = (c12 * w2p - w1q) / den
    beta = (c12 * w1q - w2p) / den
    w12 = _cross(w1, w2)
    n2 = _dot(w12, w12)
    pp = _dot(p, p)
    g2 = (pp - alpha * alpha - beta * beta - 2 * alpha * beta * c12) / n2
    scale = max(pp, 1e-30)
    if g2 < -1e-9 * scale:
        return []
    gammas = [0.0] if g2 <= 1e-14 * scale else [math.sqrt(g2), -math.sqrt(g2)]
    out = []
    for g in gammas:
        c = tuple(alpha * w1[i] + beta * w2[i] + g * w12[i] for i in range(3))
        out.append((_subproblem1(w1, c, q), _subproblem1(w2, p, c)))  # type: ignore[arg-type]
    return out


def _wrap_into(angle: float, lo: float, hi: float, tol: float = 1e-9) -> float | None:
    """angle + 2 pi k inside [lo, hi] (tolerance tol, then clipped), or None."""
    k = math.ceil((lo - tol - angle) / (2 * math.pi))
    a = angle + 2 * math.pi * k
    if a <= hi + tol:
        return min(max(a, lo), hi)
    return None


def _vec(a: np.ndarray) -> Vec:
    x, y, z = (float(v) for v in a)
    return (x, y, z)


class ClosedFormIK:
    """Closed-form IK of one :class:`ArmSpec`, with the target-independent terms precomputed.

    Written on Python floats (3-tuples): a branch is a few hundred scalar operations, where numpy's
    per-call overhead on 3-vectors costs ~5x more."""

    def __init__(self, spec: ArmSpec) -> None:
        if not supports_closed_form(spec):
            raise ValueError("this arm's axes do not have the shoulder/elbow/wrist structure closed-form IK needs")
        self.spec = spec
        w, qp = spec.omega, spec.q_points_m
        self._w = [_vec(w[j]) for j in range(6)]
        self._s = _vec(qp[0])
        self._p_GF = _vec(spec.p_GF_m)
        self._M_rows = [_vec(row) for row in spec.M_G[:3, :3]]
        u = spec.p_BF_home_m - qp[3]
        v = qp[0] - qp[3]
        self._u = _vec(u)
        self._q4s = _vec(qp[3] - qp[0])
        w4 = w[3]
        u_par, v_par = w4 * (w4 @ u), w4 * (w4 @ v)
        u_perp, v_perp = u - u_par, v - v_par
        # |R4 u - v|^2 = |u|^2 + |v|^2 - 2 (u_par.v_par + C cos t + D sin t)
        self._C = float(u_perp @ v_perp)
        self._D = float(np.cross(w4, u_perp) @ v_perp)
        self._E0 = 0.5 * (float(u @ u) + float(v @ v)) - float(u_par @ v_par)
        self._e3 = _vec(_perpendicular(w[2]))
        self._lo, self._hi = spec.lower_rad.tolist(), spec.upper_rad.tolist()

    def solve(self, X_BG: np.ndarray) -> np.ndarray:
        """Every branch within the joint limits for the target X_BG (4, 4): (k, 6) rad, k in 0..8.

        Exact up to rounding; callers verify with forward kinematics and may polish.
        """
        w, lo, hi, s = self._w, self._lo, self._hi, self._s
        rad = math.hypot(self._C, self._D)
        if rad < _TOL:
            return _EMPTY
        X = X_BG.tolist()
        R = [row[:3] for row in X[:3]]
        p = (X[0][3], X[1][3], X[2][3])
        g = self._p_GF
        f_d = tuple(_dot(R[i], g) + p[i] - s[i] for i in range(3))  # F* - s in B
        ratio = (self._E0 - 0.5 * _dot(f_d, f_d)) / rad  # type: ignore[arg-type]
        if abs(ratio) > 1.0 + 1e-12:
            return _EMPTY
        M = self._M_rows
        Rd = [[_dot(R[i], M[j]) for j in range(3)] for i in range(3)]  # R_d = R R_M^T
        b_vec = tuple(Rd[0][i] * f_d[0] + Rd[1][i] * f_d[1] + Rd[2][i] * f_d[2] for i in range(3))  # R_d^T f_d

        def R_d(v: Vec) -> Vec:
            return (_dot(Rd[0], v), _dot(Rd[1], v), _dot(Rd[2], v))  # type: ignore[arg-type]

        phi = math.atan2(self._D, self._C)
        da = math.acos(max(-1.0, min(1.0, ratio)))
        a4_roots = [phi + da] if da < 1e-12 else [phi + da, phi - da]
        sols: list[list[float]] = []
        for a4_raw in a4_roots:
            a4 = _wrap_into(a4_raw, lo[3], hi[3])
            if a4 is None:
                continue
            r = _rot_t(w[3], a4, self._q4s)  # R4^T (R4 u + q4 - s) = u + R4^T (q4 - s)
            a_vec = (self._u[0] + r[0], self._u[1] + r[1], self._u[2] + r[2])
            w3_4 = _rot_t(w[3], a4, w[2])
            e3_4 = _rot_t(w[3], a4, self._e3)
            for a5_raw, a6_raw in _subproblem2(w[4], w[5], b_vec, a_vec):  # type: ignore[arg-type]  # R5 R6 b = a
                a5, a6 = _wrap_into(a5_raw, lo[4], hi[4]), _wrap_into(a6_raw, lo[5], hi[5])
                if a5 is None or a6 is None:
                    continue
                # R_s = R_d R6^T R5^T R4^T, applied to w3 and e3
                Rs_w3 = R_d(_rot_t(w[5], a6, _rot_t(w[4], a5, w3_4)))
                Rs_e3 = R_d(_rot_t(w[5], a6, _rot_t(w[4], a5, e3_4)))
                for a1_raw, a2_raw in _subproblem2(w[0], w[1], w[2], Rs_w3):  # R1 R2 w3 = R_s w3
                    a1, a2 = _wrap_into(a1_raw, lo[0], hi[0]), _wrap_into(a2_raw, lo[1], hi[1])
                    if a1 is None or a2 is None:
                        continue
                    R3_e3 = _rot_t(w[1], a2, _rot_t(w[0], a1, Rs_e3))  # (R1 R2)^T R_s e3
                    a3 = _wrap_into(_subproblem1(w[2], self._e3, R3_e3), lo[2], hi[2])
                    if a3 is not None:
                        sols.append([a1, a2, a3, a4, a5, a6])
        return np.array(sols) if sols else _EMPTY


def ik_all(spec: ArmSpec, X_BG: np.ndarray) -> np.ndarray:
    """Every closed-form IK branch within the joint limits: (k, 6) rad (see :class:`ClosedFormIK`)."""
    return ClosedFormIK(spec).solve(X_BG)


def _perpendicular(w: np.ndarray) -> np.ndarray:
    """A unit vector orthogonal to unit w."""
    e = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e = e - w * (w @ e)
    return e / np.linalg.norm(e)
