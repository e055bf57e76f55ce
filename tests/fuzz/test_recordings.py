"""A corpus of damaged recordings made from the committed sample: truncations at every chunk boundary
(and next to it) and at random offsets, flipped bytes, zeroed ranges, swapped chunks. The readers keep
what is intact and never raise anything but a one-line ValueError; a repaired copy holds exactly the
recoverable messages; a replay of a damaged run ends in success or one line (exit 2), never changes its
source and never leaves a half-written --out."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from edgegrasp.cli import main
from edgegrasp.recording.mcap_io import read_topics, repair, scan
from edgegrasp.stages.replay import _trial_frame

from .conftest import FAST, SLOW, one_line_or_ok, profile

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "samples" / "sim_320x240"
FILES = {
    "capture": (SAMPLE / "capture.mcap").read_bytes(),
    "handeye": (SAMPLE / "handeye_capture.mcap").read_bytes(),
    "trial": (SAMPLE / "trials" / "trial_000" / "capture.mcap").read_bytes(),
}


def record_starts(raw: bytes) -> list[int]:
    """Offsets of the top-level records (chunk boundaries among them) of an intact MCAP file."""
    pos, out = 8, []
    while pos + 9 <= len(raw):
        out.append(pos)
        op, n = struct.unpack_from("<BQ", raw, pos)
        pos += 9 + n
        if op == 0x02:
            break
    return out


STARTS = {k: record_starts(v) for k, v in FILES.items()}
CHUNKS = {k: [p for p in STARTS[k] if FILES[k][p] == 0x06] for k in FILES}


@st.composite
def damaged(draw) -> tuple[str, bytes]:  # type: ignore[no-untyped-def]
    """(which file, its damaged bytes)."""
    name = draw(st.sampled_from(sorted(FILES)))
    raw = bytearray(FILES[name])
    how = draw(st.sampled_from(["cut_at_record", "cut_anywhere", "flip", "zero", "swap_chunks", "mixed"]))
    if how in ("cut_at_record", "mixed"):
        at = draw(st.sampled_from(STARTS[name])) + draw(st.sampled_from([-1, 0, 1, 9, 40]))
        raw = raw[: max(0, at)]
    if how == "cut_anywhere":
        raw = raw[: draw(st.integers(0, len(raw)))]
    if how in ("flip", "mixed") and raw:
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(raw) - 1))
            raw[i] ^= draw(st.integers(1, 255))
    if how == "zero" and raw:
        i = draw(st.integers(0, len(raw) - 1))
        raw[i : i + draw(st.integers(1, 5000))] = bytes(min(len(raw) - i, 5000))[: len(raw[i : i + 5000])]
    if how == "swap_chunks" and len(CHUNKS[name]) >= 2:
        a, b = sorted(draw(st.lists(st.sampled_from(CHUNKS[name]), min_size=2, max_size=2, unique=True)))
        ends = {p: p + 9 + struct.unpack_from("<Q", FILES[name], p + 1)[0] for p in (a, b)}
        ra, rb = raw[a : ends[a]], raw[b : ends[b]]
        raw = raw[:a] + rb + raw[ends[a] : b] + ra + raw[ends[b] :]
    return name, bytes(raw)


def check_damaged(tmp: Path, case: tuple[str, bytes]) -> None:
    name, data = case
    path = tmp / f"{name}.mcap"
    path.write_bytes(data)
    got = one_line_or_ok(lambda: scan(path, check_crcs=True))
    if got is None:  # only a file without the MCAP magic is refused outright
        assert data[:8] != FILES[name][:8]
        return
    msgs, complete = got
    if data == FILES[name]:
        assert complete
    intact = {(m.topic, m.log_time_ns, bytes(m.data)) for m in scan(SAMPLE / _rel(name))[0]}
    seen = [(m.topic, m.log_time_ns, bytes(m.data)) for m in msgs]
    assert set(seen) <= intact, "a message was read that is not in the original (CRCs are checked)"
    one_line_or_ok(
        lambda: read_topics(path, ["/camera/image", "/camera/depth", "/capture/frame", "/robot/joint_state"])
    )
    cap, why = _trial_frame(path)  # the replay's reader of a trial frame: a frame, or the reason
    assert (cap is None) == bool(why)
    fixed = tmp / f"{name}.repaired.mcap"
    n = one_line_or_ok(lambda: repair(path, fixed))
    if n is not None:
        again, ok = scan(fixed, check_crcs=True)
        assert ok and [(m.topic, m.log_time_ns, bytes(m.data)) for m in again] == seen


def _rel(name: str) -> str:
    return {"capture": "capture.mcap", "handeye": "handeye_capture.mcap", "trial": "trials/trial_000/capture.mcap"}[
        name
    ]


@pytest.mark.parametrize("n", [FAST, pytest.param(SLOW, marks=pytest.mark.slow)], ids=["fast", "slow"])
def test_damaged_recordings_are_read_for_what_is_intact(tmp_path, n):
    profile(n)(given(damaged())(lambda case: check_damaged(tmp_path, case)))()


def test_every_chunk_boundary_cut_keeps_the_messages_before_it(tmp_path):
    """Truncation at each chunk boundary: exactly the chunks before it are read back, in order."""
    for name, raw in FILES.items():
        full = [(m.topic, bytes(m.data)) for m in scan(SAMPLE / _rel(name))[0]]
        counts = []
        for at in CHUNKS[name][1:]:
            p = tmp_path / "cut.mcap"
            p.write_bytes(raw[:at])
            msgs, complete = scan(p, check_crcs=True)
            assert not complete and [(m.topic, bytes(m.data)) for m in msgs] == full[: len(msgs)]
            counts.append(len(msgs))
        assert counts == sorted(counts) and (not counts or counts[-1] < len(full))


def test_one_flipped_byte_costs_one_chunk_not_the_rest(tmp_path):
    raw = bytearray(FILES["capture"])
    first, second = CHUNKS["capture"][0], CHUNKS["capture"][1]
    raw[(first + second) // 2] ^= 0xFF  # inside the first chunk's compressed records
    p = tmp_path / "flip.mcap"
    p.write_bytes(bytes(raw))
    msgs, complete = scan(p, check_crcs=True)
    full = scan(SAMPLE / "capture.mcap")[0]
    assert not complete
    lost = len(full) - len(msgs)
    assert 0 < lost <= 64  # one chunk's worth (the writer closes a chunk every 64 messages)
    assert [bytes(m.data) for m in msgs] == [bytes(m.data) for m in full[lost:]]  # every later message is kept


REPLAY_CASES = [
    ("capture", "cut", 0.6),
    ("capture", "flip", 0.5),
    ("handeye", "cut", 0.55),
    ("handeye", "flip", 0.3),
    ("trial", "cut", 0.5),
    ("trial", "zero", 0.2),
    ("capture", "cut", 0.001),
]


@pytest.mark.parametrize(("name", "how", "where"), REPLAY_CASES)
def test_replay_of_a_damaged_run_succeeds_or_says_why_in_one_line(tmp_path, capsys, name, how, where):
    src = tmp_path / "src"
    shutil.copytree(SAMPLE, src)
    target = src / _rel(name)
    raw = bytearray(target.read_bytes())
    at = int(len(raw) * where)
    if how == "cut":
        raw = raw[:at]
    elif how == "flip":
        raw[at] ^= 0x5A
    else:
        raw[at : at + 4096] = bytes(4096)
    target.write_bytes(bytes(raw))
    before = {str(p): p.read_bytes() for p in src.rglob("*") if p.is_file()}
    out = tmp_path / "out"
    code = main(["replay", str(src), "--out", str(out), "--no-figures"])
    _, err = capsys.readouterr()
    assert code in (0, 2)
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("edgegrasp: error:")
        assert not out.exists()  # nothing half-written
    else:
        assert (out / "replay.json").is_file()
    assert {str(p): p.read_bytes() for p in src.rglob("*") if p.is_file()} == before  # the source is untouched
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporaries left
