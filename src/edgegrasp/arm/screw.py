"""Screw theory on SO(3) and SE(3), written to read like Lynch & Park, *Modern Robotics* (2017).

Conventions: a twist / screw axis is the 6-vector ``(omega, v)`` (angular first, as in the book);
``hat`` maps it to the Lie algebra, ``vee`` back. Transforms are (4, 4) ``X_AB`` (design/STYLE.md).
Every function is pure and works on float64 NumPy arrays.
"""

from __future__ import annotations

import math

import numpy as np

from edgegrasp.frames import inv_X

_EPS_SMALL_ANGLE = 1e-6  # rad: log3 switches to its series below this
_SERIES_BELOW_RAD = 1e-2  # rad: Rodrigues coefficients by Taylor series below this


def hat3(omega: np.ndarray) -> np.ndarray:
    """so(3) hat: (3,) -> skew-symmetric (3, 3), [omega] v = omega x v (L&P eq. 3.30)."""
    x, y, z = omega
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def vee3(omega_hat: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat3`: (3, 3) -> (3,)."""
    return np.array([omega_hat[2, 1], omega_hat[0, 2], omega_hat[1, 0]])


def hat6(twist: np.ndarray) -> np.ndarray:
    """se(3) hat: (omega, v) (6,) -> (4, 4) [[ [omega], v ], [0, 0]] (L&P eq. 3.71)."""
    T = np.zeros((4, 4))
    T[:3, :3] = hat3(twist[:3])
    T[:3, 3] = twist[3:]
    return T


def vee6(twist_hat: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat6`: (4, 4) -> (6,) (omega, v)."""
    return np.concatenate([vee3(twist_hat[:3, :3]), twist_hat[:3, 3]])


def _rodrigues_coefficients(theta: float) -> tuple[float, float, float]:
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3, by Taylor series below 1e-2 rad
    (the closed forms cancel catastrophically there; the series' next term is below 1e-15)."""
    if theta < _SERIES_BELOW_RAD:
        t2 = theta * theta
        return (
            1.0 - t2 / 6.0 + t2 * t2 / 120.0,
            0.5 - t2 / 24.0 + t2 * t2 / 720.0,
            1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
        )
    st, ct = math.sin(theta), math.cos(theta)
    return st / theta, (1.0 - ct) / (theta * theta), (theta - st) / (theta**3)


def exp3(omega_theta: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: exponential coordinates omega*theta (3,) -> R (3, 3) (L&P eq. 3.51)."""
    A, B, _ = _rodrigues_coefficients(float(np.linalg.norm(omega_theta)))
    W = hat3(omega_theta)
    return np.eye(3) + A * W + B * (W @ W)


def log3(R: np.ndarray) -> np.ndarray:
    """Matrix logarithm of SO(3): R (3, 3) -> omega*theta (3,), theta in [0, pi] (L&P Alg. 3.1).

    Accurate over the whole range: near 0 a Taylor series, near pi the axis is taken from the
    symmetric part of R, whose sign is fixed by the skew part.
    """
    s_vec = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # sin(th) w
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    s = float(np.linalg.norm(s_vec))
    theta = math.atan2(s, c)
    if theta < _EPS_SMALL_ANGLE:
        return s_vec * (1.0 + theta * theta / 6.0)
    if c >= 0.0:
        return s_vec * (theta / s)
    # theta in (pi/2, pi]: R = c I + s [w] + (1 - c) w w^T, so w w^T = (sym(R) - c I) / (1 - c).
    B = (0.5 * (R + R.T) - c * np.eye(3)) / (1.0 - c)
    k = int(np.argmax(np.diag(B)))
    omega = B[:, k] / math.sqrt(max(B[k, k], 1e-300))
    if float(omega @ s_vec) < 0.0:
        omega = -omega
    return omega * theta


def exp6(twist_theta: np.ndarray) -> np.ndarray:
    """Exponential of se(3): S*theta (6,) -> X (4, 4) in closed form (L&P Prop. 3.25, eq. 3.88).

    With W = [omega*theta]: R = I + A W + B W^2 and p = (I + B W + C W^2) v*theta, which is
    G(theta) v of the book written so it holds for any |omega| including 0 (pure translation).
    """
    A, B, C = _rodrigues_coefficients(float(np.linalg.norm(twist_theta[:3])))
    W = hat3(twist_theta[:3])
    WW = W @ W
    X = np.eye(4)
    X[:3, :3] = np.eye(3) + A * W + B * WW
    X[:3, 3] = (np.eye(3) + B * W + C * WW) @ twist_theta[3:]
    return X


def log6(X: np.ndarray) -> np.ndarray:
    """Logarithm of SE(3): X (4, 4) -> S*theta (6,) (omega*theta, v*theta) (L&P Alg. 3.2).

    v*theta = G^-1(theta) p with G^-1 = I/theta - [w]/2 + (1/theta - cot(theta/2)/2) [w]^2,
    written with omega*theta so it stays finite as theta -> 0.
    """
    omega_theta = log3(X[:3, :3])
    p = X[:3, 3]
    theta = float(np.linalg.norm(omega_theta))
    W = hat3(omega_theta)
    if theta < 1e-4:
        k = 1.0 / 12.0 + theta * theta / 720.0
    else:
        k = (1.0 - 0.5 * theta / math.tan(0.5 * theta)) / (theta * theta)
    v_theta = p - 0.5 * (W @ p) + k * (W @ (W @ p))
    return np.concatenate([omega_theta, v_theta])


def adjoint(X: np.ndarray) -> np.ndarray:
    """Adjoint representation [Ad_X] (6, 6) for (omega, v) twists (L&P Def. 3.20)."""
    R = X[:3, :3]
    Ad = np.zeros((6, 6))
    Ad[:3, :3] = R
    Ad[3:, 3:] = R
    Ad[3:, :3] = hat3(X[:3, 3]) @ R
    return Ad


def screw_axis_revolute(omega: np.ndarray, q_point: np.ndarray) -> np.ndarray:
    """Screw axis of a pure rotation: S = (omega, -omega x q) (L&P eq. 3.76 with h = 0)."""
    omega = np.asarray(omega, dtype=float)
    return np.concatenate([omega, -np.cross(omega, np.asarray(q_point, dtype=float))])


def poe_space(S_list: np.ndarray, M: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Space-frame product of exponentials (L&P eq. 4.14).

    S_list: (n, 6) screw axes in the space frame at home; M: (4, 4) home pose; theta: (n,) rad.
    Returns X (4, 4) = exp([S1] t1) ... exp([Sn] tn) M.
    """
    X = np.eye(4)
    for S, t in zip(S_list, theta, strict=True):
        X = X @ exp6(S * t)
    return X @ M


def jacobian_space(S_list: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Space Jacobian J_s (6, n): column i = Ad(e^[S1]t1 ... e^[S(i-1)]t(i-1)) S_i (L&P eq. 5.11)."""
    n = len(S_list)
    J = np.zeros((6, n))
    X = np.eye(4)
    for i in range(n):
        J[:, i] = adjoint(X) @ S_list[i]
        X = X @ exp6(S_list[i] * theta[i])
    return J


def jacobian_body(S_list: np.ndarray, M: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Body Jacobian J_b (6, n) = [Ad_{X_sb^-1}] J_s (L&P eq. 5.22), twists in the end-effector frame."""
    return adjoint(inv_X(poe_space(S_list, M, theta))) @ jacobian_space(S_list, theta)


def body_screws(S_list: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Body-frame screw axes B_i = [Ad_{M^-1}] S_i (L&P eq. 4.16), (n, 6)."""
    return (adjoint(inv_X(M)) @ np.asarray(S_list).T).T
