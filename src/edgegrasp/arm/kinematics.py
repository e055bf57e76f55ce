"""Forward kinematics of an :class:`ArmSpec` by the space-frame product of exponentials.

Single configurations give full transforms and Jacobians (Lynch & Park ch. 4-5); many configurations
give points only, vectorised over samples with no Python loop per sample (this feeds the Monte Carlo
workspace analysis: millions of samples).
"""

from __future__ import annotations

import numpy as np

from edgegrasp.arm import screw
from edgegrasp.arm.spec import ArmSpec


def fk_X_BG(spec: ArmSpec, q_rad: np.ndarray) -> np.ndarray:
    """TCP pose X_BG (4, 4) for one configuration q_rad (6,) (L&P eq. 4.14)."""
    q = spec.check_q(q_rad)
    if q.ndim != 1:
        raise ValueError(f"fk_X_BG takes one configuration (6,), got {q.shape}; use tcp_positions for many")
    return screw.poe_space(spec.screws, spec.M_G, q)


def fk_p_BF(spec: ArmSpec, q_rad: np.ndarray) -> np.ndarray:
    """Wrist centre p_BF (3,) m for one configuration: the PoE applied to the home point."""
    M_F = np.eye(4)
    M_F[:3, 3] = spec.p_BF_home_m
    q = spec.check_q(q_rad)
    return screw.poe_space(spec.screws, M_F, q)[:3, 3]


def jacobian_space(spec: ArmSpec, q_rad: np.ndarray) -> np.ndarray:
    """Space Jacobian J_s (6, 6), rows (omega, v) in B (L&P eq. 5.11)."""
    return screw.jacobian_space(spec.screws, spec.check_q(q_rad))


def jacobian_body(spec: ArmSpec, q_rad: np.ndarray) -> np.ndarray:
    """Body Jacobian J_b (6, 6), rows (omega, v) in G (L&P eq. 5.22)."""
    return screw.jacobian_body(spec.screws, spec.M_G, spec.check_q(q_rad))


def _rotate_about_axis(
    p: tuple[np.ndarray, np.ndarray, np.ndarray],
    omega: np.ndarray,
    q_point: np.ndarray,
    c: np.ndarray,
    s: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotate points (x, y, z column arrays) about the line through q_point along unit omega.

    Rodrigues on vectors: v' = v c + (w x v) s + w (w . v)(1 - c), with v = p - q. An axis along a
    coordinate axis (every joint of our arm) takes a 2-D rotation, far cheaper than the general case.
    """
    v = [p[i] - q_point[i] if q_point[i] != 0.0 else p[i] for i in range(3)]
    nz = np.flatnonzero(np.abs(omega) > 0.0)
    if len(nz) == 1:  # axis-aligned: rotate in the plane (i, j) orthogonal to axis k
        k = int(nz[0])
        sign = 1.0 if omega[k] > 0 else -1.0
        i, j = (k + 1) % 3, (k + 2) % 3
        ss = s if sign > 0 else -s
        out = [np.empty(0)] * 3
        out[i] = v[i] * c - v[j] * ss
        out[j] = v[i] * ss + v[j] * c
        out[k] = v[k]
    else:
        wx, wy, wz = (float(a) for a in omega)
        dot = wx * v[0] + wy * v[1] + wz * v[2]
        cross = (wy * v[2] - wz * v[1], wz * v[0] - wx * v[2], wx * v[1] - wy * v[0])
        one_c = 1.0 - c
        out = [v[i] * c + cross[i] * s + float(omega[i]) * dot * one_c for i in range(3)]
    return (
        out[0] + q_point[0] if q_point[0] != 0.0 else out[0],
        out[1] + q_point[1] if q_point[1] != 0.0 else out[1],
        out[2] + q_point[2] if q_point[2] != 0.0 else out[2],
    )


def transform_home_point_columns(
    spec: ArmSpec, q_rad: np.ndarray, p_home: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As :func:`transform_home_point`, but returns the x, y, z columns as contiguous (n,) arrays."""
    q = np.asarray(q_rad)
    if q.ndim != 2 or q.shape[1] != 6:
        raise ValueError(f"joint angles must have shape (n, 6), got {q.shape}")
    dtype = q.dtype if q.dtype in (np.float32, np.float64) else np.dtype(np.float64)
    q = q.astype(dtype, copy=False)
    n = q.shape[0]
    p0 = np.asarray(p_home, dtype=np.float64)
    pts: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    for j in range(5, -1, -1):
        w, qj = spec.omega[j], spec.q_points_m[j]
        a = q[:, j] if q.flags.f_contiguous else np.ascontiguousarray(q[:, j])
        if pts is None:
            v0 = p0 - qj
            if np.linalg.norm(np.cross(w, v0)) < 1e-15:
                continue  # the point lies on this axis: the rotation leaves it where it is
            # First joint that moves the (still constant) point: p = q + A c + B s + C with
            # A = v - w (w.v), B = w x v, C = w (w.v) (Rodrigues on a constant vector).
            c, s_ = np.cos(a), np.sin(a)
            A, B, C = v0 - w * (w @ v0), np.cross(w, v0), w * (w @ v0) + qj
            pts = tuple(_affine(c, s_, A[i], B[i], C[i], n, dtype) for i in range(3))  # type: ignore[assignment]
            continue
        pts = _rotate_about_axis(pts, w.astype(dtype), qj.astype(dtype), np.cos(a), np.sin(a))
    if pts is None:
        return tuple(np.full(n, p0[i], dtype=dtype) for i in range(3))  # type: ignore[return-value]
    return pts


def _affine(c: np.ndarray, s: np.ndarray, A: float, B: float, C: float, n: int, dtype: np.dtype) -> np.ndarray:
    """A c + B s + C, skipping the zero terms."""
    out: np.ndarray | None = None
    if A != 0.0:
        out = c * dtype.type(A)
    if B != 0.0:
        out = s * dtype.type(B) if out is None else out + s * dtype.type(B)
    if out is None:
        return np.full(n, C, dtype=dtype)
    if C != 0.0:
        out += dtype.type(C)
    return out


def transform_home_point(spec: ArmSpec, q_rad: np.ndarray, p_home: np.ndarray) -> np.ndarray:
    """Positions of a point fixed to the last link, for many configurations (vectorised PoE).

    q_rad: (n, 6) joint angles (float32 or float64; the result has the same dtype). p_home: (3,)
    the point's position at home in B. Returns (n, 3) in B. Applies exp([S6] a6) first and
    exp([S1] a1) last, as p = e^[S1]a1 ... e^[S6]a6 p_home; a joint whose axis passes through the
    still-unmoved point leaves it fixed and is skipped exactly (joints 5, 6 for the wrist centre).
    """
    return np.stack(transform_home_point_columns(spec, q_rad, p_home), axis=1)


def wrist_centres(spec: ArmSpec, q_rad: np.ndarray) -> np.ndarray:
    """Wrist centre p_BF for many configurations: q_rad (n, 6) -> (n, 3) m in B."""
    return transform_home_point(spec, q_rad, spec.p_BF_home_m)


def tcp_positions(spec: ArmSpec, q_rad: np.ndarray) -> np.ndarray:
    """TCP p_BG for many configurations: q_rad (n, 6) -> (n, 3) m in B."""
    return transform_home_point(spec, q_rad, spec.M_G[:3, 3])
