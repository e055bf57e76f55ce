"""The run directory: a versioned contract every stage writes into and every reader checks.

    RUN/
      meta/info.json      format version, scenario, every stage's settings, code version, per-stage
                          files with sha256 and inputs keys
      capture.mcap        frames, calibration, transforms, scene (the capture stage)
      <stage files>       each later stage's MCAP / Parquet / JSON

Readers refuse an unknown format version with a clear message. Format 2 records the settings of every
stage (``settings``: {stage: config record}, read by edgegrasp.stages.run); format 1 recorded only the
scenario and is read with the settings format 1 was made with (edgegrasp.stages.run.FORMAT_1_SETTINGS).
info.json is rewritten atomically each time a stage registers its files, under an exclusive lock
(``meta/info.lock``, fcntl) held from the read to the rename: stages running side by side in worker
processes (edgegrasp.stages.pool) do not erase each other's entries.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Self

from edgegrasp import __version__
from edgegrasp.atomic import atomic_write_text

FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)  # 1: no recorded settings (read with format 1's)
INFO = Path("meta") / "info.json"
INFO_LOCK = Path("meta") / "info.lock"


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class RunDir:
    """A run directory and its metadata."""

    root: Path
    info: dict

    @classmethod
    def create(cls, root: str | Path, scenario: dict, settings: dict | None = None,
               code_version: str = __version__) -> Self:  # fmt: skip
        """Start a run (the folder may exist; an existing info.json is replaced) with its scenario and
        the settings of its stages (JSON objects)."""
        info = {"format_version": FORMAT_VERSION, "code_version": code_version, "scenario": scenario,
                "settings": settings or {}, "stages": {}}  # fmt: skip
        r = cls(Path(root).absolute(), info)
        (r.root / "meta").mkdir(parents=True, exist_ok=True)
        r._write()
        return r

    @classmethod
    def open(cls, root: str | Path) -> Self:
        """Open an existing run; ValueError if it is not one or its format is unknown."""
        path = Path(root) / INFO
        try:
            info = json.loads(path.read_bytes().decode("utf-8"))
        except FileNotFoundError:
            raise ValueError(f"{root} is not an edgegrasp run (no {INFO})") from None
        except IsADirectoryError:
            raise ValueError(f"{root} is not an edgegrasp run ({INFO} is a folder)") from None
        except OSError as exc:
            raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise ValueError(f"{path} is not a JSON file (damaged or not written by edgegrasp)") from None
        if not isinstance(info, dict):
            raise ValueError(f"{path} must hold a JSON object, not a {type(info).__name__}")
        version = info.get("format_version")
        if version not in READABLE_VERSIONS or isinstance(version, bool):
            raise ValueError(
                f"{root}: recording format version {version!r} is not supported (this edgegrasp reads "
                f"{', '.join(map(str, READABLE_VERSIONS))})"
            )
        if not isinstance(info.get("scenario"), dict):
            raise ValueError(f"{path} has no scenario object (not a complete edgegrasp run)")
        if not isinstance(info.setdefault("stages", {}), dict):
            raise ValueError(f"{path}: 'stages' must be an object")
        if not isinstance(info.setdefault("settings", {}), dict):
            raise ValueError(f"{path}: 'settings' must be an object")
        return cls(Path(root).absolute(), info)

    def _write(self) -> None:
        atomic_write_text(self.root / INFO, json.dumps(self.info, indent=2, sort_keys=True) + "\n")

    @contextmanager
    def _updating(self) -> Iterator[None]:
        """Re-read info.json, let the block change ``info``, write it back: one writer at a time."""
        with open(self.root / INFO_LOCK, "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                self.info = RunDir.open(self.root).info
                yield
                self._write()
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def path(self, name: str) -> Path:
        return self.root / name

    def is_done(self, stage: str, key: str) -> bool:
        """Whether the stage was registered with this inputs key and its files are intact (a rerun of
        the same scenario and settings skips it)."""
        self.info = RunDir.open(self.root).info
        entries = self.info["stages"].get(stage)
        if entries is None or self.info.get("stage_keys", {}).get(stage) != key:
            return False
        paths = [(self.root / e["path"], e["sha256"]) for e in entries]
        return all(p.is_file() and sha256_file(p) == sha for p, sha in paths)

    def set_settings(self, settings: dict) -> None:
        """Record the settings of the run's stages (the latest run's; each stage's inputs key guards
        what may be reused)."""
        with self._updating():
            self.info["settings"] = settings

    def refresh(self) -> Self:
        """Re-read info.json (stages run through another RunDir object register there)."""
        self.info = RunDir.open(self.root).info
        return self

    def mark(self, stage: str, key: str) -> None:
        """Record the inputs key of a registered stage (see is_done)."""
        with self._updating():
            self.info.setdefault("stage_keys", {})[stage] = key

    def register(self, stage: str, files: list[Path | str], key: str | None = None) -> None:
        """Record a stage's files (relative to the run) with size and sha256, and the key of its inputs.
        Re-reads info.json first, so stages that hold their own RunDir do not erase each other's entries."""
        entries = []
        for f in files:
            p = self.root / f if not Path(f).is_absolute() else Path(f)
            entries.append({"path": str(p.relative_to(self.root)), "bytes": p.stat().st_size, "sha256": sha256_file(p)})
        with self._updating():
            if key is not None:
                self.info.setdefault("stage_keys", {})[stage] = key
            self.info["stages"][stage] = entries

    def unregister(self, stage: str) -> None:
        """Forget a stage (its files and inputs key), e.g. a trial the run no longer holds."""
        with self._updating():
            self.info["stages"].pop(stage, None)
            self.info.get("stage_keys", {}).pop(stage, None)

    def verify(self) -> list[str]:
        """Problems found (missing files, changed hashes); empty when the run is intact."""
        problems = []
        for stage, entries in self.info["stages"].items():
            for e in entries:
                p = self.root / e["path"]
                if not p.is_file():
                    problems.append(f"{stage}: {e['path']} is missing")
                elif sha256_file(p) != e["sha256"]:
                    problems.append(f"{stage}: {e['path']} changed since it was written")
        return problems
