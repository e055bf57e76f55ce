"""Rigid-transform helpers and the one place where foreign frame conventions are converted.

Our convention (design/STYLE.md): ``X_AB`` is a (4, 4) homogeneous transform, the pose of frame B in
frame A; ``R_AB`` its (3, 3) rotation, ``p_AB`` its (3,) translation in metres. Quaternions are
(x, y, z, w) with w >= 0 when we produce them. Roll-pitch-yaw is URDF's fixed-axis convention:
``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

Foreign conventions handled here and nowhere else:
- PyBullet: positions + quaternions (x, y, z, w).
- Pinocchio: ``pin.SE3`` placements (``data.oMf[i]`` is our ``X_BG`` for frame G), and spatial
  vectors ordered (linear, angular) where Lynch & Park order twists (angular, linear).
- OpenCV: ``rvec, tvec`` mapping points of frame a into frame b, i.e. our ``X_ba``.
"""

from __future__ import annotations

import math

import numpy as np


def make_X(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Homogeneous transform from rotation (3, 3) and translation (3,) -> (4, 4)."""
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    return X


def inv_X(X: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (4, 4), exploiting R^-1 = R^T."""
    R = X[:3, :3]
    Xi = np.eye(4)
    Xi[:3, :3] = R.T
    Xi[:3, 3] = -R.T @ X[:3, 3]
    return Xi


def rot_x(angle_rad: float) -> np.ndarray:
    """Rotation (3, 3) about x by angle_rad."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Rotation (3, 3) about y by angle_rad."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation (3, 3) about z by angle_rad."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_R(rpy_rad: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw (3,) rad -> R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy_rad)
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def R_to_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_to_R` -> (3,) rad; pitch in [-pi/2, pi/2] (yaw = 0 at gimbal lock)."""
    cos_pitch = math.hypot(R[0, 0], R[1, 0])
    pitch = math.atan2(-R[2, 0], cos_pitch)
    if cos_pitch < 1e-12:
        return np.array([math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0])
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def quat_xyzw_to_R(quat_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> rotation (3, 3). Normalises the input."""
    x, y, z, w = np.asarray(quat_xyzw, dtype=float) / np.linalg.norm(quat_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def R_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) -> unit quaternion (x, y, z, w) with w >= 0 (Shepperd's method)."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    quat = np.array(q)
    quat /= np.linalg.norm(quat)
    return -quat if quat[3] < 0 else quat


def rotation_angle_rad(R: np.ndarray) -> float:
    """Angle (rad, in [0, pi]) of a rotation matrix, computed robustly near 0 and pi."""
    s = 0.5 * math.sqrt((R[2, 1] - R[1, 2]) ** 2 + (R[0, 2] - R[2, 0]) ** 2 + (R[1, 0] - R[0, 1]) ** 2)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    return math.atan2(s, c)


def pose_error(X_est: np.ndarray, X_true: np.ndarray) -> tuple[float, float]:
    """The one pose discrepancy: (rotation angle rad of R_est^T R_true, distance m between the origins).
    (The angle of R_est^T R_true equals that of X_est inv(X_true)'s rotation: conjugate rotations.)"""
    d = X_est[:3, 3] - X_true[:3, 3]
    return rotation_angle_rad(X_est[:3, :3].T @ X_true[:3, :3]), math.sqrt(float(d @ d))


# --- PyBullet -----------------------------------------------------------------------------------


def X_from_pybullet(position: tuple[float, ...], quat_xyzw: tuple[float, ...]) -> np.ndarray:
    """PyBullet (position, quaternion xyzw) -> X (4, 4)."""
    return make_X(quat_xyzw_to_R(np.asarray(quat_xyzw)), np.asarray(position, dtype=float))


def X_to_pybullet(X: np.ndarray) -> tuple[list[float], list[float]]:
    """X (4, 4) -> PyBullet (position, quaternion xyzw) lists."""
    return X[:3, 3].tolist(), R_to_quat_xyzw(X[:3, :3]).tolist()


# --- Pinocchio ----------------------------------------------------------------------------------


def X_from_pin(placement) -> np.ndarray:  # type: ignore[no-untyped-def]
    """pin.SE3 (e.g. ``data.oMf[i]``) -> X (4, 4)."""
    return np.array(placement.homogeneous)


def pin_from_X(X: np.ndarray):  # type: ignore[no-untyped-def]
    """X (4, 4) -> pin.SE3."""
    import pinocchio as pin

    return pin.SE3(np.ascontiguousarray(X[:3, :3]), np.ascontiguousarray(X[:3, 3]))


def twist_from_pin(vector_lin_ang: np.ndarray) -> np.ndarray:
    """Pinocchio spatial vector / Jacobian rows (linear, angular) -> Lynch & Park (angular, linear).

    Works on a (6,) vector or a (6, n) Jacobian.
    """
    v = np.asarray(vector_lin_ang)
    return np.concatenate([v[3:6], v[0:3]], axis=0)


# --- OpenCV -------------------------------------------------------------------------------------


def R_from_rvec(rvec: np.ndarray) -> np.ndarray:
    """OpenCV's rotation vector (3,) or (3, 1) (axis * angle, rad) -> R (3, 3) (cv2.Rodrigues)."""
    import cv2

    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3, 1))
    return R  # type: ignore[no-any-return]


def rvec_from_R(R: np.ndarray) -> np.ndarray:
    """R (3, 3) -> OpenCV's rotation vector (3,) (axis * angle, rad)."""
    import cv2

    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=float))
    return rvec.ravel()  # type: ignore[no-any-return]


def X_from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """OpenCV's (rvec, tvec) of a pose that maps points of frame a into frame b: our X_ba (4, 4)."""
    return make_X(R_from_rvec(rvec), np.asarray(tvec, dtype=float).ravel())


def project_points(p_A: np.ndarray, X_CA: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Pixels (n, 2) of points p_A (n, 3) m in frame A, seen by the camera C at X_CA (the pose of A in
    C), through K (3, 3) and Brown-Conrady distortion (k1, k2, p1, p2, k3) (cv2.projectPoints)."""
    import cv2

    pts = np.asarray(p_A, dtype=float).reshape(-1, 1, 3)
    uv, _ = cv2.projectPoints(pts, rvec_from_R(X_CA[:3, :3]), X_CA[:3, 3], K, np.asarray(dist, dtype=float))
    return uv.reshape(-1, 2)  # type: ignore[no-any-return]
