"""Generated inputs a user might hand us (scenario JSON, poses CSV, intrinsics JSON, board specs, CLI
numbers): each ends in a valid record or one line naming the problem, never another exception, and
nothing outside the output changes."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from edgegrasp.camera.board import BoardSpec
from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.handeye.views import read_poses
from edgegrasp.planning.grasp import PlanConfig
from edgegrasp.scenario import Scenario, load_scenario
from edgegrasp.scenes import default_scenario

from .conftest import FAST, SLOW, one_line_or_ok, profile

SCENARIO = json.loads(json.dumps(default_scenario(0, 3).to_json_dict()))  # lists, as a file holds
INTRINSICS = {
    "format": 1,
    "camera_matrix": [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]],
    "dist_coeffs": [-0.1, 0.05, 0.0, 0.0, 0.0],
    "image_size_px": [640, 480],
    "rms_px": 0.2,
}

nasty_numbers = st.sampled_from(
    [
        math.nan,
        math.inf,
        -math.inf,
        -1,
        0,
        -0.0,
        1e308,
        -1e308,
        2**63,
        2**64 + 1,
        -(2**63) - 1,
        10**30,
        1e-320,
        3,
        100_000,
        True,
        False,
    ]
)
json_leaf = st.one_of(
    nasty_numbers,
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.text(max_size=12),
    st.none(),
)
json_value = st.recursive(
    json_leaf,
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=3),
    max_leaves=6,
)


def _paths(d: object, prefix: tuple = ()) -> list[tuple]:
    """Every key path into a nested JSON value."""
    out = [prefix] if prefix else []
    if isinstance(d, dict):
        for k, v in d.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out += _paths(v, (*prefix, i))
    return out


SCENARIO_PATHS = _paths(SCENARIO)
INTRINSICS_PATHS = _paths(INTRINSICS)


@st.composite
def mutated(draw, base: dict, paths: list[tuple]) -> dict:  # type: ignore[no-untyped-def]
    """base with 1-3 values replaced (by nasty numbers, strings, lists, objects) or removed."""
    d = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths))
        parent = d
        try:
            for k in path[:-1]:
                parent = parent[k]
            if draw(st.integers(0, 9)) == 0 and isinstance(parent, dict):
                parent.pop(path[-1], None)
            else:
                parent[path[-1]] = draw(json_value)
        except (KeyError, IndexError, TypeError):
            continue
    return d


def _write_json(path: Path, obj: object) -> Path:
    path.write_text(json.dumps(obj, allow_nan=True))
    return path


def check_scenario(tmp: Path, d: dict) -> None:
    p = _write_json(tmp / "scenario.json", d)
    sc = one_line_or_ok(lambda: load_scenario(p))
    if sc is not None:  # accepted: then it is a scenario every stage can run
        assert isinstance(sc, Scenario) and sc.validate() is sc
        nums = [x for x in _flat(sc.to_json_dict()) if isinstance(x, float)]
        assert all(math.isfinite(x) for x in nums)
        assert 0 <= sc.seed < 2**63 and sc.camera.width_px <= 4096


def _flat(x: object) -> list:
    if isinstance(x, dict):
        return [y for v in x.values() for y in _flat(v)]
    if isinstance(x, list | tuple):
        return [y for v in x for y in _flat(v)]
    return [x]


def check_intrinsics(tmp: Path, d: object) -> None:
    p = _write_json(tmp / "intrinsics.json", d)
    intr = one_line_or_ok(lambda: CameraIntrinsics.read(p))
    if intr is not None:
        assert intr.K[0, 0] > 0 and intr.K[1, 1] > 0 and np.all(np.isfinite(intr.K)) and np.all(np.isfinite(intr.dist))


def check_poses(tmp: Path, data: bytes) -> None:
    p = tmp / "poses.csv"
    p.write_bytes(data)
    poses = one_line_or_ok(lambda: read_poses(p))
    if poses is not None:
        for X in poses.values():
            assert X.shape == (4, 4) and np.all(np.isfinite(X))
            assert np.allclose(X[:3, :3] @ X[:3, :3].T, np.eye(3), atol=1e-6)


def check_board(spec: str) -> None:
    b = one_line_or_ok(lambda: BoardSpec.parse(spec))
    if b is not None:
        assert 2 <= b.cols <= 100 and 2 <= b.rows <= 100 and 0 < b.square_m <= 10
        assert len(b.object_points()) > 0


HEADER = "image,x_m,y_m,z_m,qx,qy,qz,qw\n"
csv_row = st.lists(
    st.one_of(st.sampled_from(["nan", "inf", "-1e400", "1", "0", "", "x", "0.5"]), st.floats().map(repr)),
    min_size=0,
    max_size=9,
).map(lambda r: ",".join(r))
csv_text = st.one_of(
    st.lists(csv_row, max_size=5).map(
        lambda rows: (HEADER + "\n".join(f"img{i}.png,{r}" for i, r in enumerate(rows))).encode()
    ),
    st.binary(max_size=300),
    st.text(max_size=200).map(lambda t: (HEADER + t).encode("utf-8", "surrogatepass")),
)
board_spec = st.one_of(
    st.text(max_size=40),
    st.builds(
        lambda k, c, r, sq, m, d: f"{k}:{c}x{r}:{sq}" + (f":{m}:{d}" if k == "charuco" else ""),
        st.sampled_from(["chessboard", "charuco", "CHESSBOARD", "x"]),
        st.integers(-3, 10**6),
        st.integers(-3, 300),
        st.one_of(st.floats(), st.sampled_from(["nan", "0.03", "-1", "1e400"])),
        st.one_of(st.floats(), st.just("0.02")),
        st.sampled_from(["DICT_5X5_100", "__class__", "DICT_", "detectMarkers", "DICT_4X4_50"]),
    ),
)


def _wrap(check, strategy, n):  # type: ignore[no-untyped-def]
    return profile(n)(given(strategy)(check))


@pytest.mark.parametrize("n", [FAST, pytest.param(SLOW, marks=pytest.mark.slow)], ids=["fast", "slow"])
def test_scenario_files(tmp_path, n):
    _wrap(lambda d: check_scenario(tmp_path, d), mutated(SCENARIO, SCENARIO_PATHS), n)()


@pytest.mark.parametrize("n", [FAST, pytest.param(SLOW, marks=pytest.mark.slow)], ids=["fast", "slow"])
def test_intrinsics_files(tmp_path, n):
    _wrap(lambda d: check_intrinsics(tmp_path, d), st.one_of(mutated(INTRINSICS, INTRINSICS_PATHS), json_value), n)()


@pytest.mark.parametrize("n", [FAST, pytest.param(SLOW, marks=pytest.mark.slow)], ids=["fast", "slow"])
def test_poses_files(tmp_path, n):
    _wrap(lambda b: check_poses(tmp_path, b), csv_text, n)()


@pytest.mark.parametrize("n", [FAST, pytest.param(SLOW, marks=pytest.mark.slow)], ids=["fast", "slow"])
def test_board_specs(n):
    _wrap(check_board, board_spec, n)()


def test_the_scenario_fuzzer_reaches_both_outcomes(tmp_path):
    """A fuzzer that only ever produced errors (or only successes) would prove little."""
    ok = load_scenario(_write_json(tmp_path / "s.json", SCENARIO))
    assert ok.seed == 0
    bad = copy.deepcopy(SCENARIO)
    bad["objects"][0]["xy_B_m"][0] = math.nan  # accepted (and reported "success") before validation
    with pytest.raises(ValueError, match=r"objects\[0\]\.xy_B_m\[0\] must be a finite number"):
        load_scenario(_write_json(tmp_path / "s.json", bad))


number_text = st.one_of(
    st.floats().map(repr),
    st.integers(-(2**70), 2**70).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e400", "", " ", "0x10", "1,2", "١", "--q", "3.0.1", "1e-400"]),
)
vector_text = st.lists(number_text, min_size=0, max_size=8).map(" ".join)


@st.composite
def cli_numbers(draw) -> list[str]:  # type: ignore[no-untyped-def]
    """Argument lists of the quick commands (fk, ik, grasp-ik) and of the workspace's flags with values
    that must be refused before any sampling."""
    cmd = draw(st.sampled_from(["fk", "ik", "grasp-ik", "workspace"]))
    if cmd == "fk":
        return ["fk", "--q", draw(vector_text), *(["--ignore-limits"] if draw(st.booleans()) else [])]
    if cmd == "ik":
        args = ["ik", "--xyz", draw(vector_text), "--rpy", draw(vector_text), "--timeout-ms", draw(number_text)]
        return [*args, "--mode", draw(st.sampled_from(["pose", "position", "x"])), "--seed", draw(number_text)]
    if cmd == "grasp-ik":
        return ["grasp-ik", "--xyz", draw(vector_text), "--yaw", draw(number_text), "--max-tilt-deg", draw(number_text)]
    flag = draw(st.sampled_from(["--samples", "--layers", "--sectors", "--chunk-size", "--workers", "--seed",
                                 "--pseudo-factor"]))  # fmt: skip
    bad = draw(st.sampled_from(["-1", "0", "nan", "inf", "-inf", str(2**70), "abc", "1e400", "-0.0"]))
    if flag in ("--chunk-size", "--seed") and bad in ("0", "-0.0"):
        bad = "-5"
    return ["workspace", flag, bad, "--no-reach", "--no-plots"]  # the caller adds an --out that must stay unwritten


def check_cli(args: list[str], capsys, tmp: Path) -> None:  # type: ignore[no-untyped-def]
    from edgegrasp.cli import main

    never = tmp / "never"
    if args[0] == "workspace":
        args = [*args, "--out", str(never), "--cache", str(tmp / "cache")]
    code = main(args)  # an exception escaping here is the traceback a user would see
    out, err = capsys.readouterr()
    assert code in (0, 2), (args, code, err)
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("edgegrasp: error:"), (args, err)
    else:
        assert json.loads(out) and args[0] != "workspace", args
    assert not never.exists() and not (tmp / "cache").exists()


@pytest.mark.parametrize("n", [FAST, pytest.param(SLOW, marks=pytest.mark.slow)], ids=["fast", "slow"])
def test_cli_numbers(capsys, tmp_path, n):
    _wrap(lambda a: check_cli(a, capsys, tmp_path), cli_numbers(), n)()


PLAN_NUMBERS = [f.name for f in dataclasses.fields(PlanConfig) if f.type in ("float", "int")]


@pytest.mark.parametrize("n", [FAST, pytest.param(SLOW, marks=pytest.mark.slow)], ids=["fast", "slow"])
def test_any_number_in_a_plan_setting_is_a_plan_or_one_line_naming_the_field(n):
    """PlanConfig (what `--set plan.X=V` and a recorded settings file build): any float or int in any of
    its number fields gives a config holding it, or one line naming that field."""
    assert len(PLAN_NUMBERS) >= 15
    numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10))

    @profile(n)
    @given(st.sampled_from(PLAN_NUMBERS), numbers)
    def check(name, value):
        got = one_line_or_ok(lambda: dataclasses.replace(PlanConfig(), **{name: value}))
        if got is None:
            with pytest.raises(ValueError, match=name):
                dataclasses.replace(PlanConfig(), **{name: value})
        else:
            assert getattr(got, name) == value and math.isfinite(value) and value >= 0

    check()
