"""On-disk store of chunk results, addressed by their cache key (what makes runs resumable).

A chunk file is written under a temporary name and renamed, so a killed run leaves either a whole
chunk or none. Prefect's task cache (pipelines/workspace.py) and the plain CLI both read this store.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from edgegrasp.atomic import atomic_write_bytes
from edgegrasp.workspace.sampling import ChunkExtrema, Grids


def default_store_dir() -> Path:
    """$EDGEGRASP_CACHE/workspace-chunks, else $XDG_CACHE_HOME (or ~/.cache)/edgegrasp/workspace-chunks."""
    if "EDGEGRASP_CACHE" in os.environ:
        return Path(os.environ["EDGEGRASP_CACHE"]) / "workspace-chunks"
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "edgegrasp" / "workspace-chunks"


class ChunkStore:
    """Chunk results keyed by :func:`edgegrasp.workspace.sampling.chunk_key`."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, key: str) -> Path:
        return self.root / f"{key}.npz"

    def get(self, key: str) -> ChunkExtrema | None:
        """The stored chunk, or None when absent or unreadable (then it is recomputed)."""
        p = self.path(key)
        try:
            return ChunkExtrema.from_bytes(p.read_bytes())
        except Exception:  # cut short, garbled (BadZipFile, bad CRC, zlib), wrong shapes: a miss, recomputed
            return None

    def get_valid(self, key: str, grids: Grids, samples: int) -> ChunkExtrema | None:
        """The stored chunk if it loads and has this grid geometry's shapes and this sample count."""
        hit = self.get(key)
        return hit if hit is not None and hit.fits(grids) and hit.samples == samples else None

    def put(self, key: str, chunk: ChunkExtrema) -> tuple[Path, str]:
        """Write atomically; returns the path and the sha256 of its bytes."""
        blob = chunk.to_bytes()
        self.root.mkdir(parents=True, exist_ok=True)
        return atomic_write_bytes(self.path(key), blob), hashlib.sha256(blob).hexdigest()
