"""Every random stream of a run, named in one place: ``STREAM.rng(seed, index)``.

A stream's generator is ``np.random.default_rng(key)`` with a key built from the scenario's seed, the
stream's number and, for per-item streams, the item's index (view, trial, scene), so items are
independent of each other and of how many there are. The keys are those the recordings were made
with (placement's key puts the index before the number, as it always has); changing one changes
every recording's bytes, so a new stream takes a new number.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Stream:
    name: str
    number: int
    per: str = ""  # what the index counts ("" for one stream per seed)
    index_first: bool = False  # key [seed, index, number] (placement) instead of [seed, number, index]

    def key(self, seed: int, index: int | None = None) -> list[int]:
        if (index is None) != (self.per == ""):
            raise ValueError(f"stream {self.name}: {'an index' if self.per else 'no index'} expected ({self.per})")
        if index is None:
            return [seed, self.number]
        return [seed, index, self.number] if self.index_first else [seed, self.number, index]

    def rng(self, seed: int, index: int | None = None) -> np.random.Generator:
        return np.random.default_rng(self.key(seed, index))


CAPTURE_BOARD_POSES = Stream("capture board poses", 1)
CAPTURE_NOISE = Stream("capture sensor noise", 2, per="view")
HANDEYE_CONFIGURATIONS = Stream("hand-eye arm configurations", 3)
HANDEYE_NOISE = Stream("hand-eye sensor noise", 4, per="view")
# scene s of a run: 0 the scenario's own objects, 1 + k trial k, 1000 + k perception evaluation scene k
PLACEMENT = Stream("object placement", 7, per="scene", index_first=True)
EVALUATION_NOISE = Stream("perception evaluation sensor noise", 11, per="scene", index_first=True)
TRIAL_NOISE = Stream("trial sensor noise", 17, per="trial")
# scene s of a suite's run (edgegrasp.suites): its objects and, for some suites, its light
SUITE_PLACEMENT = Stream("suite scene", 23, per="scene")
# trial k of a two-arm carry run (stages/carry.py): its object, start and goal
CARRY_TRIAL = Stream("carry trial", 29, per="trial")
# ... its camera's sensor noise (a carry that perceives its object): frame 2k the empty table, 2k + 1 the object
CARRY_NOISE = Stream("carry sensor noise", 31, per="frame")
ALL = (CAPTURE_BOARD_POSES, CAPTURE_NOISE, HANDEYE_CONFIGURATIONS, HANDEYE_NOISE, PLACEMENT, EVALUATION_NOISE,
       TRIAL_NOISE, SUITE_PLACEMENT, CARRY_TRIAL, CARRY_NOISE)  # fmt: skip  # a run's streams: distinct numbers

# `edgegrasp demo` (the arm foundation's checks; no camera, no run directory): its own seed's streams
ARM_DEMO_FK = Stream("arm demo FK configurations", 0)
ARM_DEMO_IK_POSES = Stream("arm demo IK targets and seeds", 1)
ARM_DEMO_IK_RESTARTS = Stream("arm demo IK restarts", 2, per="pose")
# The workspace analysis draws chunk i from default_rng([workspace seed, i]) (workspace/sampling.py): a
# seed of its own, recorded in its report, so its key has no stream number.


def trial_scene(trial: int) -> int:
    """The placement scene of trial k (scene 0 is the scenario's own objects)."""
    return 1 + trial


def evaluation_scene(k: int) -> int:
    """The placement scene of perception evaluation scene k."""
    return 1000 + k
