"""The CLI as a user runs it: JSON out, one-line errors with exit status 2."""

import json
import subprocess
import sys

import numpy as np
import pytest

CLI = [sys.executable, "-m", "edgegrasp.cli"]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120)


def test_help_reads_well():
    """Every command is listed, and its own --help opens with its docstring's first sentence."""
    import typer.main

    from edgegrasp.cli import app

    group = typer.main.get_command(app)
    names = sorted(group.commands)  # type: ignore[attr-defined]
    assert {"fk", "ik", "grasp-ik", "urdf", "demo", "run", "replay", "batch", "workspace", "perceive"} <= set(names)
    from typer.testing import CliRunner

    r = run("--help")  # the installed entry point, in its own process
    assert r.returncode == 0
    runner = CliRunner()
    for cmd in names:  # each command's help in this process (a process each cost ~1 s)
        assert cmd in r.stdout, cmd
        h = runner.invoke(app, [cmd, "--help"], terminal_width=100)
        first = (group.commands[cmd].help or "").strip().splitlines()[0]  # type: ignore[attr-defined]
        assert h.exit_code == 0 and first, cmd
        assert " ".join(first.split()[:4]) in " ".join(h.output.split()), (cmd, first)


def test_fk_prints_pose_json():
    r = run("fk", "--q", "0.3 0.4 0.5 1.0 -0.2 0.6")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert np.allclose(out["X_BG"]["xyz_m"], (0.4134, -0.0170, -0.3158), atol=5e-5)
    assert np.allclose(out["p_BF_m"], (0.3027, -0.0597, -0.3339), atol=5e-5)
    assert len(out["X_BG"]["quat_xyzw"]) == 4 and np.array(out["X_BG"]["X"]).shape == (4, 4)
    left = json.loads(run("fk", "--q", "0.3,0.4,0.5,1.0,-0.2,0.6", "--arm", "left").stdout)
    assert np.allclose(left["X_BG"]["xyz_m"], (0.4134, 0.0170, -0.3158), atol=5e-5)


def test_ik_round_trip_through_the_cli():
    fk = json.loads(run("fk", "--q", "0.3 0.4 0.5 1.0 -0.2 0.6").stdout)
    xyz = " ".join(map(str, fk["X_BG"]["xyz_m"]))
    rpy = " ".join(map(str, fk["X_BG"]["rpy_rad"]))
    r = run("ik", "--xyz", xyz, "--rpy", rpy)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["success"] and out["error"] < 1e-5
    assert np.allclose(out["X_BG_reached"]["xyz_m"], fk["X_BG"]["xyz_m"], atol=1e-6)


def test_ik_unreachable_is_an_answer_not_an_error():
    r = run("ik", "--xyz", "0.9 0 0", "--rpy", "3.14159 0 0")
    assert r.returncode == 0
    out = json.loads(r.stdout)
    assert out["success"] is False and "unreachable" in out["reason"]


def test_grasp_ik_cli():
    out = json.loads(run("grasp-ik", "--xyz", "0.25 -0.1 -0.3", "--yaw", "0.3", "--symmetry", "box").stdout)
    assert out["success"] and out["tilt_rad"] <= 0.7854


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("fk", "--q", "1 2 3"), "expected 6 numbers"),
        (("fk", "--q", "0 0 nan 0 0 0"), "finite"),
        (("fk", "--q", "0 0 0 -1 0 0"), "outside its limits"),
        (("fk", "--q", "0 0 0 0 0 0", "--arm", "middle"), "unknown arm"),
        (("ik", "--xyz", "0.2 0 -0.3"), "--rpy is required"),
        (("ik", "--xyz", "0.2 0 -0.3", "--rpy", "0 0 0", "--mode", "fly"), "unknown mode"),
        (("ik", "--xyz", "a b c", "--rpy", "0 0 0"), "expected 3 numbers"),
        (("grasp-ik", "--xyz", "0.2 0 -0.3", "--symmetry", "sphere"), "symmetry"),
        (("fk", "--bogus"), "No such option"),
        (("teleport",), "No such command"),
    ],
)
def test_bad_input_one_line_exit_2(args, needle):
    r = run(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("edgegrasp: error:"), r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr


def test_urdf_command_writes_atomically(tmp_path):
    out = tmp_path / "robot.urdf"
    r = run("urdf", "--out", str(out), "--variant", "torso")
    assert r.returncode == 0, r.stderr
    assert out.read_text().startswith("<robot") and not list(tmp_path.glob(".*tmp"))
    r = run("urdf", "--out", "/proc/nope/robot.urdf")
    assert r.returncode == 2 and "cannot write" in r.stderr


def test_fk_ignore_limits_flag():
    r = run("fk", "--q", "0 0 0 -1 0 0", "--ignore-limits")
    assert r.returncode == 0, r.stderr


def test_the_arm_demo_and_make_demo_write_to_different_folders():
    """`edgegrasp demo` and `make demo` both defaulted to recordings/demo and wrote different things there."""
    import re
    from pathlib import Path

    import typer.main

    from edgegrasp.cli import app

    demo = typer.main.get_command(app).commands["demo"]  # type: ignore[attr-defined]
    (out,) = [p.default for p in demo.params if p.name == "out"]
    makefile = (Path(__file__).resolve().parents[1] / "Makefile").read_text()
    make_out = re.search(r"^demo:.*\n\t.*--out (\S+)", makefile, re.M)
    assert make_out is not None and Path(str(out)) == Path("recordings/arm_demo")
    assert Path(make_out.group(1)) == Path("recordings/demo") != Path(str(out))
