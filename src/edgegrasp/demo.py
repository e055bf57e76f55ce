"""`make demo` until the grasp pipeline exists: a small, real run of the arm foundation.

1. Forward kinematics: the screw-theory PoE against Pinocchio (loading the generated URDF) on random
   configurations. 2. IK round trips (FK of random q, then IK from a random seed), closed form + DLS
   and DLS alone. 3. Grasp reachability of the arm.md grasp family over the table region in front of
   the right shoulder. 4. The workspace analysis of both arms at 500,000 samples (plots included).
   Writes the URDFs, ``workspace/`` and ``demo_report.json`` into the output folder.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from edgegrasp import streams
from edgegrasp.arm.ik import IkConfig, solve_ik
from edgegrasp.arm.kinematics import fk_X_BG
from edgegrasp.arm.model import ArmModel
from edgegrasp.arm.reach import grasp_reachability
from edgegrasp.arm.spec import default_arm
from edgegrasp.arm.urdf import arm_urdf, torso_urdf, write_urdf
from edgegrasp.atomic import atomic_write_text

# Table region of design/arm.md ("what was measured"), grasp height just above a table at -0.33 m.
TABLE_X_M = (0.15, 0.35)
TABLE_Y_M = (-0.30, 0.10)
GRASP_Z_M = -0.30
GRID_STEP_M = 0.05
OBJECT_YAW_SAMPLES = 4
WORKSPACE_SAMPLES = 500_000


def _ik_round_trips(arm: ArmModel, n: int, seed: int, method: str) -> dict[str, object]:
    rng = streams.ARM_DEMO_IK_POSES.rng(seed)
    cfg = IkConfig(method=method)  # type: ignore[arg-type]
    times, ok = [], 0
    for i in range(n):
        X = arm.fk(rng.uniform(arm.lower_rad, arm.upper_rad))
        res = solve_ik(
            arm, X, rng.uniform(arm.lower_rad, arm.upper_rad), cfg, streams.ARM_DEMO_IK_RESTARTS.rng(seed, i)
        )
        times.append(res.time_ms)
        ok += res.success
    return {"method": method, "poses": n, "success_rate": ok / n, "median_ms": float(np.median(times))}


def run_demo(out: Path, samples: int, seed: int, echo: Callable[[str], None]) -> Path:
    """Run the three checks, print a short report through echo, write outputs; returns the report path.
    ``out`` must be new, empty or an earlier demo's output (edgegrasp.safety); it is held throughout."""
    from edgegrasp.safety import claim_output, write_marker

    with claim_output(out, "demo"):
        Path(out).mkdir(parents=True, exist_ok=True)
        write_marker(out, "demo")
        return _run_demo(Path(out), samples, seed, echo)


def _run_demo(out: Path, samples: int, seed: int, echo: Callable[[str], None]) -> Path:
    arm = ArmModel(default_arm("right"))
    spec = arm.spec
    echo(f"edgegrasp demo: arm foundation (spec {spec.spec_hash()[:12]}, seed {seed})")
    d_pos = _check_fk(arm, samples, seed, echo)
    ik_stats = [_ik_round_trips(arm, samples, seed, m) for m in ("auto", "dls")]
    echo(f"2. IK round trips on {samples} random reachable poses (random seed configuration, 5 ms budget):")
    for s in ik_stats:
        echo(f"   {s['method']:>4}: {100 * float(s['success_rate']):.1f} % solved, median {s['median_ms']:.3f} ms")  # type: ignore[arg-type]
    reach = _check_reach(arm, echo)
    ws = _check_workspace(out, seed, echo)
    urdfs = {
        "right_arm": write_urdf(arm_urdf(default_arm("right")), out / "right_arm.urdf"),
        "left_arm": write_urdf(arm_urdf(default_arm("left")), out / "left_arm.urdf"),
        "torso": write_urdf(torso_urdf(), out / "torso.urdf"),
    }
    report = {
        "spec_hash": spec.spec_hash(),
        "seed": seed,
        "fk_poe_vs_pinocchio_max_m": d_pos,
        "ik": ik_stats,
        "reachability": reach,
        "urdf": {k: str(v) for k, v in urdfs.items()},
        "workspace": ws,
    }
    return atomic_write_text(out / "demo_report.json", json.dumps(report, indent=2) + "\n")


def _check_fk(arm: ArmModel, samples: int, seed: int, echo: Callable[[str], None]) -> float:
    """1. The largest TCP distance (m) between our PoE and Pinocchio's FK on random configurations."""
    spec = arm.spec
    Q = streams.ARM_DEMO_FK.rng(seed).uniform(spec.lower_rad, spec.upper_rad, (samples, 6))
    d_pos = max(float(np.linalg.norm(fk_X_BG(spec, q)[:3, 3] - arm.fk(q)[:3, 3])) for q in Q)
    echo(f"1. FK, PoE vs Pinocchio on {samples} random configurations: max TCP difference {d_pos:.2e} m")
    q_ref = np.array([0.3, 0.4, 0.5, 1.0, -0.2, 0.6])
    echo(f"   q = {q_ref.tolist()} -> p_BG = {np.round(arm.fk(q_ref)[:3, 3], 4).tolist()} m")
    return d_pos


def _check_reach(arm: ArmModel, echo: Callable[[str], None]) -> dict[str, object]:
    """3. The grasp family's reachability over the table region (printed as a grid)."""
    xs = np.arange(TABLE_X_M[0], TABLE_X_M[1] + 1e-9, GRID_STEP_M)
    ys = np.arange(TABLE_Y_M[0], TABLE_Y_M[1] + 1e-9, GRID_STEP_M)
    yaws = np.arange(OBJECT_YAW_SAMPLES) * (math.pi / OBJECT_YAW_SAMPLES)
    t0 = time.perf_counter()
    rmap = grasp_reachability(arm, xs, ys, GRASP_Z_M, yaws, "parallel")
    echo(
        f"3. Grasp reachability at z_B = {GRASP_Z_M} m, tilt <= 45 deg, {len(yaws)} object yaws "
        f"({time.perf_counter() - t0:.1f} s): share of yaws with a feasible grasp"
    )
    echo("   y\\x  " + " ".join(f"{x:5.2f}" for x in xs))
    for iy in range(len(ys) - 1, -1, -1):
        echo(f"  {ys[iy] + 0.0:5.2f}  " + " ".join(f"{v:5.2f}" for v in rmap.fraction_yaws[iy]))
    echo(
        f"   mean over the region: {rmap.fraction_yaws.mean():.3f} of yaws, "
        f"{rmap.fraction_family.mean():.3f} of the family members"
    )
    return {"z_m": GRASP_Z_M, "xs_m": xs.tolist(), "ys_m": ys.tolist(), "fraction_yaws": rmap.fraction_yaws.tolist(),
            "fraction_family": rmap.fraction_family.tolist()}  # fmt: skip


def _check_workspace(out: Path, seed: int, echo: Callable[[str], None]) -> dict:
    """4. Both arms' TCP workspace and the cooperative volume (plots in out/workspace/)."""
    from edgegrasp.workspace.run import ReachConfig, run_workspace
    from edgegrasp.workspace.sampling import WorkspaceConfig

    t0 = time.perf_counter()
    ws = run_workspace("dual", WorkspaceConfig(samples=WORKSPACE_SAMPLES, seed=seed), out / "workspace", None,
                       reach=ReachConfig())  # fmt: skip
    echo(
        f"4. Workspace, Monte Carlo with {WORKSPACE_SAMPLES:,} samples per arm ({time.perf_counter() - t0:.1f} s): "
        f"volume {ws['right']['volume_m3']:.3f} m^3 per arm, cooperative {ws['cooperative_volume_m3']:.3f} m^3; "  # type: ignore[index]
        f"plots in {out / 'workspace'}/{{right,left,dual}}/*.png"
    )
    return ws
