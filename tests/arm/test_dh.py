"""A generic PoE built from DH parameters reproduces the published Puma 560 pose (shared/data)."""

import math
import re

import numpy as np

from edgegrasp.arm.dh import DHRow, dh_fk, dh_poe


def _puma(shared_data) -> tuple[list[DHRow], np.ndarray, np.ndarray, np.ndarray]:
    """Parse DH rows, qn and the published pose from puma560_rvc3.txt."""
    text = (shared_data / "puma560_rvc3.txt").read_text()
    alpha = {"+pi/2": math.pi / 2, "-pi/2": -math.pi / 2, "0": 0.0}
    rows = []
    for m in re.finditer(r"^\s*([1-6])\s+([-\d.]+)(?:\s*\([^)]*\))?\s+([-\d.]+)\s+(\S+)\s*$", text, re.M):
        rows.append(DHRow(d_m=float(m.group(2)), a_m=float(m.group(3)), alpha_rad=alpha[m.group(4)]))
    assert len(rows) == 6
    qn = np.array([0, math.pi / 4, math.pi, 0, math.pi / 4, 0])
    assert "qn = [0, pi/4, pi, 0, pi/4, 0]" in text
    block = text.split("fkine")[1].splitlines()[1:4]
    T = np.array([[float(v) for v in line.split()] for line in block])
    return rows, qn, T[:, :3], T[:, 3]


def test_puma560_published_pose(shared_data):
    rows, qn, R_pub, p_pub = _puma(shared_data)
    X = dh_poe(rows, qn)
    assert np.allclose(X[:3, 3], p_pub, atol=1e-4)
    assert np.allclose(X[:3, :3], R_pub, atol=1e-4)


def test_puma560_zero_pose(shared_data):
    rows, _, _, _ = _puma(shared_data)
    assert np.allclose(dh_poe(rows, np.zeros(6))[:3, 3], (0.4521, -0.1500, 1.1036), atol=1e-4)


def test_poe_from_dh_equals_chained_dh(shared_data):
    rows, _, _, _ = _puma(shared_data)
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.uniform(-math.pi, math.pi, 6)
        assert np.allclose(dh_poe(rows, q), dh_fk(rows, q), atol=1e-12)


def test_ur5_from_the_same_file_is_consistent(shared_data):
    """UR5 DH from the same file: PoE and chained DH agree (no published pose; a second chain shape)."""
    text = (shared_data / "puma560_rvc3.txt").read_text()
    lines = text.splitlines()
    line = lines[next(i for i, ln in enumerate(lines) if ln.startswith("UR5 (CB3")) + 1]
    nums = [
        [float(x) for x in grp.split(",")]
        for grp in re.findall(r"\[([^\]]+)\]", line.replace("pi/2", str(math.pi / 2)))
    ]
    d, a, alpha = nums
    assert len(d) == len(a) == len(alpha) == 6
    rows = [DHRow(d[i], a[i], alpha[i]) for i in range(6)]
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(-math.pi, math.pi, 6)
        assert np.allclose(dh_poe(rows, q), dh_fk(rows, q), atol=1e-12)
