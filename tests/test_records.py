"""Typed records to and from JSON rows; named random streams."""

import dataclasses
import math

import numpy as np
import pytest

from edgegrasp import streams
from edgegrasp.records import from_json, to_json, units


def test_every_stage_settings_record_round_trips_through_json():
    from edgegrasp.stages.run import RunSettings

    s = RunSettings()
    back = RunSettings.from_json_dict(to_json(s))
    assert back == s and back.plan.family.ik == s.plan.family.ik  # nested records too
    changed = s.with_sets({"perceive": {"grow_px": 0}, "execute": {"hold_s": 0.5}})
    assert RunSettings.from_json_dict(changed.to_json_dict()) == changed and changed.perceive.grow_px == 0


@pytest.mark.parametrize(
    ("patch", "needle"),
    [
        ({"calibrate": {"max_rounds": "3"}}, "settings.calibrate.max_rounds must be an integer"),
        ({"calibrate": {"coverage_grid": [8]}}, "settings.calibrate.coverage_grid must be a list of 2"),
        ({"handeye": {"setup": "eye-on-shoulder"}}, "settings.handeye.setup must be one of"),
        ({"plan": {"family": {"ik": {"timeout_ms": True}}}}, "settings.plan.family.ik.timeout_ms must be a number"),
        ({"perceive": {"min_heigth_m": 0.01}}, "has no field 'min_heigth_m'"),
        ({"execute": {"grip_force_N": -1.0}}, "grip_force_N must be > 0"),
        ({"online": []}, "settings.online must be an object"),
    ],
)
def test_bad_settings_are_named(patch, needle):
    from edgegrasp.stages.run import RunSettings

    with pytest.raises(ValueError, match=None) as exc:
        RunSettings.from_json_dict(patch)
    assert needle in str(exc.value), exc.value


def test_a_trial_result_row_has_every_field_with_units_and_reads_back():
    from edgegrasp.stages.trial import TrialResult

    r = TrialResult(3, seed=7, pos_err_mm=1.25, q_grasp_rad=(0.1, -0.2), success=None)
    row = r.to_row()
    assert list(row) == [f.name for f in dataclasses.fields(TrialResult)] and row["q_grasp_rad"] == [0.1, -0.2]
    assert TrialResult.from_row(row) == r
    assert units(TrialResult)["pos_err_mm"] == "mm" and units(TrialResult)["execute_s"] == "s"
    with pytest.raises(ValueError, match=r"TrialResult\.planned must be true or false"):
        TrialResult.from_row(row | {"planned": "yes"})
    with pytest.raises(ValueError, match="has no field 'colour'"):
        TrialResult.from_row(row | {"colour": "red"})


def test_json_null_reads_as_nan_for_a_plain_float_field():
    @dataclasses.dataclass(frozen=True)
    class R:
        x_m: float = 0.0

    assert math.isnan(from_json(R, {"x_m": None}).x_m)


def test_streams_keep_the_keys_the_recordings_were_made_with_and_are_distinct():
    assert streams.CAPTURE_NOISE.key(5, 2) == [5, 2, 2] and streams.PLACEMENT.key(5, 1) == [5, 1, 7]
    assert streams.TRIAL_NOISE.key(5, 3) == [5, 17, 3] and streams.CAPTURE_BOARD_POSES.key(5) == [5, 1]
    assert len({s.number for s in streams.ALL}) == len(streams.ALL)
    a, b = streams.TRIAL_NOISE.rng(0, 0).random(4), streams.TRIAL_NOISE.rng(0, 1).random(4)
    assert not np.array_equal(a, b) and np.array_equal(a, np.random.default_rng([0, 17, 0]).random(4))
    with pytest.raises(ValueError, match="an index expected"):
        streams.TRIAL_NOISE.key(0)
    with pytest.raises(ValueError, match="no index expected"):
        streams.HANDEYE_CONFIGURATIONS.key(0, 1)
