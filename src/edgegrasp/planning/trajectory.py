"""Joint-space trajectories with a quintic (minimum-jerk) time law under velocity and acceleration limits.

A segment q(t) = q0 + (q1 - q0) s(tau), tau = t / T, s = 10 tau^3 - 15 tau^4 + 6 tau^5 (zero velocity and
acceleration at both ends; Lynch & Park, sec. 9.2). Peak |qd| = 1.875 |dq| / T and peak |qdd| =
5.7735 |dq| / T^2, so the shortest T meeting the limits is max_i max(1.875 |dq_i| / v_i,
sqrt(5.7735 |dq_i| / a_i)).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from edgegrasp.robot.interface import JointTrajectory

PEAK_VEL = 1.875
PEAK_ACC = 10.0 / math.sqrt(3.0)  # 5.7735


def segment_duration_s(q0: np.ndarray, q1: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> float:
    dq = np.abs(np.asarray(q1) - np.asarray(q0))
    return float(max(np.max(PEAK_VEL * dq / v_max), np.max(np.sqrt(PEAK_ACC * dq / a_max)), 1e-3))


def joined(a: JointTrajectory, b: JointTrajectory) -> JointTrajectory:
    """Trajectory a, then b (which starts where a ends, at rest): b's samples after its first, its times
    shifted to a's end."""
    return JointTrajectory(np.concatenate([a.t_s, a.t_s[-1] + b.t_s[1:]]), np.vstack([a.q_rad, b.q_rad[1:]]),
                           np.vstack([a.qd_rad_s, b.qd_rad_s[1:]]))  # fmt: skip


def quintic(
    waypoints: Sequence[np.ndarray], v_max: np.ndarray, a_max: np.ndarray, rate_hz: float = 240.0,
    min_segment_s: float = 0.2,
) -> tuple[JointTrajectory, list[float]]:  # fmt: skip
    """Rest-to-rest quintic segments through waypoints (each (6,) rad), sampled at rate_hz; returns the
    trajectory and the start time of each waypoint."""
    if len(waypoints) < 2:
        raise ValueError("a trajectory needs at least two waypoints")
    ts, qs, qds, starts = [], [], [], [0.0]
    t0 = 0.0
    dt = 1.0 / rate_hz
    for k in range(len(waypoints) - 1):
        q0, q1 = np.asarray(waypoints[k], float), np.asarray(waypoints[k + 1], float)
        T = max(segment_duration_s(q0, q1, v_max, a_max), min_segment_s)
        n = max(2, math.ceil(T / dt))
        tau = np.arange(0 if k == 0 else 1, n + 1) / n
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        sd = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        ts.append(t0 + tau * T)
        qs.append(q0 + np.outer(s, q1 - q0))
        qds.append(np.outer(sd, q1 - q0))
        t0 += T
        starts.append(t0)
    return JointTrajectory(np.concatenate(ts), np.vstack(qs), np.vstack(qds)), starts
