"""Grasp reachability over a table plane: which points the grasp family of design/arm.md reaches.

For each grid point (x, y) at height z in B and each object yaw sample, every member of the grasp
family (tilt <= max_tilt, azimuths, the object's yaw symmetries) is solved by closed-form IK (all
branches, exact) and counted as reached when a branch lies within the joint limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from edgegrasp.arm.ik import GraspFamilyConfig, IkConfig, Symmetry, grasp_candidates, reach_check, solve_ik
from edgegrasp.arm.model import ArmModel


@dataclass(frozen=True)
class ReachabilityMap:
    """fraction_family[iy, ix]: share of all (yaw sample, family member) pairs reached at that point;
    fraction_yaws[iy, ix]: share of object yaw samples with at least one feasible grasp."""

    xs_m: np.ndarray  # (nx,)
    ys_m: np.ndarray  # (ny,)
    z_m: float
    object_yaws_rad: np.ndarray  # (k,)
    symmetry: str
    fraction_family: np.ndarray  # (ny, nx)
    fraction_yaws: np.ndarray  # (ny, nx)


def _reached(arm: ArmModel, X_BG: np.ndarray, ik_cfg: IkConfig) -> bool:
    if reach_check(arm, X_BG, "pose") is not None:
        return False
    if arm.closed_form is not None:
        return len(arm.closed_form.solve(X_BG)) > 0
    return solve_ik(arm, X_BG, None, ik_cfg).success


def grasp_reachability(
    arm: ArmModel,
    xs_m: np.ndarray,
    ys_m: np.ndarray,
    z_m: float,
    object_yaws_rad: np.ndarray,
    symmetry: Symmetry = "parallel",
    family: GraspFamilyConfig | None = None,
) -> ReachabilityMap:
    """Reachability of the grasp family on the grid xs_m x ys_m at height z_m (all in B, metres)."""
    cfg = family or GraspFamilyConfig()
    xs, ys, yaws = (np.asarray(a, dtype=float) for a in (xs_m, ys_m, object_yaws_rad))
    if xs.ndim != 1 or ys.ndim != 1 or yaws.ndim != 1 or min(len(xs), len(ys), len(yaws)) == 0:
        raise ValueError("grid axes and yaw samples must be non-empty 1-D arrays")
    frac_family = np.zeros((len(ys), len(xs)))
    frac_yaws = np.zeros((len(ys), len(xs)))
    for iy, y in enumerate(ys):
        for ix, x in enumerate(xs):
            hits = total = yaws_ok = 0
            for yaw in yaws:
                ok = [
                    _reached(arm, c.X_BG, cfg.ik)
                    for c in grasp_candidates(np.array([x, y, z_m]), float(yaw), symmetry, cfg)
                ]
                hits += sum(ok)
                total += len(ok)
                yaws_ok += any(ok)
            frac_family[iy, ix] = hits / total
            frac_yaws[iy, ix] = yaws_ok / len(yaws)
    return ReachabilityMap(xs, ys, float(z_m), yaws, symmetry, frac_family, frac_yaws)
