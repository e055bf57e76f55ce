"""Grasp reachability over the table plane (the zone design/arm.md reports)."""

import numpy as np
import pytest

from edgegrasp.arm.model import ArmModel
from edgegrasp.arm.reach import grasp_reachability
from edgegrasp.arm.spec import default_arm


def test_the_preferred_zone_is_reached_and_a_point_beyond_the_reach_is_not():
    arm = ArmModel(default_arm("right"))
    z = -0.31  # a 4 cm object's centre on the default table (top at z_B = -0.33)
    m = grasp_reachability(arm, np.array([0.25, 1.0]), np.array([-0.10]), z, np.array([0.0, np.pi / 2]), "box")
    assert m.fraction_yaws[0, 0] == 1.0 and m.fraction_family[0, 0] > 0.0
    assert m.fraction_yaws[0, 1] == 0.0 and m.fraction_family[0, 1] == 0.0  # 1 m out: beyond 0.518 m + hand
    with pytest.raises(ValueError, match="non-empty"):
        grasp_reachability(arm, np.array([]), np.array([0.0]), z, np.array([0.0]))
