"""Security rules that keep: nothing is ever unpickled from a cache or an input, every server we start
listens on 127.0.0.1, and names from scenarios and recordings never become file paths."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "recordings" / "samples" / "sim_320x240"
CODE = [p for d in ("src", "pipelines", "benchmarks", "recordings") for p in (REPO / d).rglob("*.py")]

UNSAFE = [
    (re.compile(r"\b(c?pickle|cloudpickle|dill|joblib|shelve|marshal)\.(load|loads|Unpickler|open)\b"), "unpickles"),
    (re.compile(r"^\s*import (c?pickle|cloudpickle|dill|shelve)\b|^\s*from (c?pickle|cloudpickle|dill) import", re.M),
     "imports a pickle module"),
    (re.compile(r"allow_pickle\s*=\s*True"), "loads pickled arrays"),
    (re.compile(r"PickleSerializer|result_serializer\s*=\s*[\"'](compressed/)?pickle"),
     "persists Prefect results as pickles"),
    (re.compile(r"persist_result\s*=\s*True"), "persists Prefect results (the record file names its own serializer)"),
    (re.compile(r"\byaml\.load\(|yaml\.unsafe_load|\beval\(|\bexec\("), "evaluates input as code"),
]  # fmt: skip


def test_no_code_unpickles_or_evaluates_anything():
    found = []
    for path in CODE:
        text = path.read_text()
        for pattern, why in UNSAFE:
            for m in pattern.finditer(text):
                line = text.count("\n", 0, m.start()) + 1
                found.append(f"{path.relative_to(REPO)}:{line} {why}: {m.group(0).strip()}")
    assert not found, "\n".join(found)


def test_every_numpy_load_refuses_pickles():
    calls = [(p, m) for p in CODE for m in re.finditer(r"np\.load\((.*)", p.read_text())]
    assert calls, "the chunk store reads npz: this test must see that call"
    for path, m in calls:
        assert "allow_pickle=False" in m.group(1), f"{path.relative_to(REPO)}: {m.group(0)}"


def test_the_scanner_would_catch_a_pickle_load():
    bad = "import pickle\nx = pickle.loads(blob)\nnp.load(f, allow_pickle=True)\n"
    assert sum(bool(p.search(bad)) for p, _ in UNSAFE) == 3


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as /proc/net/tcp has them) of sockets listening on port."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.rsplit(":", 1)
            if state == "0A" and int(p, 16) == port:  # 0A: LISTEN
                out.append(addr)
    return out


@pytest.mark.service  # a real Prefect API (the session's harness): `make test-services`
def test_the_embedded_prefect_server_listens_on_loopback_only(prefect_harness):
    from urllib.parse import urlsplit

    from prefect.settings import PREFECT_API_URL

    port = urlsplit(PREFECT_API_URL.value()).port
    assert port is not None
    addrs = _listening(port)
    assert addrs and all(a == "0100007F" for a in addrs), addrs  # 127.0.0.1, little-endian hex


def test_recorded_object_names_never_become_paths(tmp_path, capsys):
    """A recording whose trial names its objects like paths: the replay refuses that trial with the
    reason and writes nothing outside --out (and no file named after an object)."""
    from mcap.writer import CompressionType, Writer

    from edgegrasp.cli import main
    from edgegrasp.recording.mcap_io import scan

    src = tmp_path / "src"
    shutil.copytree(SAMPLE, src)
    cap = src / "trials" / "trial_000" / "capture.mcap"
    msgs = scan(cap)[0]
    evil = "../../../escaped"
    with open(cap, "wb") as f:  # the same messages, every object renamed
        w = Writer(f, compression=CompressionType.NONE)
        w.start()
        ids: dict[tuple, int] = {}
        for m in msgs:
            key = (m.topic, m.encoding, m.schema.name if m.schema else "")
            if key not in ids:
                sid = w.register_schema(m.schema.name, m.schema.encoding, m.schema.data) if m.schema else 0
                ids[key] = w.register_channel(m.topic, m.encoding, sid)
            data = bytes(m.data)
            if m.encoding == "json":
                text = data.decode()
                for o in json.loads(text).get("objects", []):
                    text = text.replace(json.dumps(o["name"]), json.dumps(evil))
                data = text.encode()
            w.add_message(ids[key], m.log_time_ns, data, m.log_time_ns)
        w.finish()
    outside_before = sorted(p.name for p in tmp_path.parent.iterdir())
    out = tmp_path / "out"
    assert main(["replay", str(src), "--out", str(out), "--no-figures"]) == 0, capsys.readouterr().err
    import pyarrow.parquet as pq

    (result,) = pq.read_table(out / "summary.parquet").to_pylist()
    assert result["failure_stage"] == "replay" and "a name is" in result["reason"], result
    assert sorted(p.name for p in tmp_path.parent.iterdir()) == outside_before
    assert not [p for p in tmp_path.rglob("*") if "escaped" in p.name]


@pytest.mark.parametrize("name", ["../x", "a/b", ".hidden", "", "x" * 65, "c:\\x", "nul\x00"])
def test_scenario_object_names_are_plain(name):
    from edgegrasp.scenario import ObjectSpec, Scenario

    o = ObjectSpec(name, "box", (0.04, 0.04, 0.04), (1.0, 0.0, 0.0, 1.0), (0.25, -0.1), 0.0)
    with pytest.raises(ValueError, match="a name is"):
        Scenario(objects=(o,)).validate()
