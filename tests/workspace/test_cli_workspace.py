"""`edgegrasp workspace` as a user runs it."""

import json
import subprocess
import sys

import pytest

CLI = [sys.executable, "-m", "edgegrasp.cli", "workspace"]


def test_workspace_cli_runs_and_reuses_its_cache(tmp_path):
    args = ["--samples", "200000", "--out", str(tmp_path / "o"), "--cache", str(tmp_path / "c"), "--no-reach"]
    r = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["right"]["chunks_computed"] == 4 and (tmp_path / "o" / "layers.png").is_file()
    r = subprocess.run([*CLI, *args, "--no-plots"], capture_output=True, text=True, timeout=300)
    assert json.loads(r.stdout)["right"]["chunks_reused"] == 4 and "up_to_date" not in json.loads(r.stdout)
    r = subprocess.run([*CLI, *args, "--no-plots", "--prefect"], capture_output=True, text=True, timeout=300)
    assert json.loads(r.stdout)["up_to_date"] is True  # the same inputs again: the folder is the answer, at once


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--samples", "0"], "--samples"),
        (["--samples", "-3"], "--samples"),
        (["--layers", "0"], "--layers"),
        (["--sectors", "0"], "--sectors"),
        (["--arm", "both"], "unknown arm"),
        (["--fit", "spline"], "fit"),
        (["--out", "/proc/no/such/place"], "cannot write"),
    ],
)
def test_workspace_cli_bad_input(tmp_path, args, needle):
    r = subprocess.run(
        [*CLI, "--cache", str(tmp_path / "c"), "--samples", "1000", *args], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("edgegrasp: error:") and r.stderr.count("\n") == 1 and needle in r.stderr
    assert "Traceback" not in r.stderr
