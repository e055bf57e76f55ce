"""Write files so that nothing half-written is ever left behind: temp name in the same folder, then rename.

Every temporary is named ``.<final name>.<pid>@<host>.<random>.tmp``, so the next holder of an output
can tell a dead process's leftovers (removed by :func:`clean_stale_temporaries`) from a live one's.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_TEMP = re.compile(r"^\..+\.(?P<pid>\d+)@(?P<host>[A-Za-z0-9_-]*)\.[A-Za-z0-9_]+\.tmp$")
_OLD = re.compile(r"^\..+\.old-(?P<pid>\d+)$")


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", socket.gethostname())


def temp_prefix(final_name: str) -> str:
    """The prefix of this process's temporaries for ``final_name`` (mkstemp/mkdtemp add the rest)."""
    return f".{final_name}.{os.getpid()}@{_host()}."


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stale(name: str) -> bool:
    """Whether a file name is a temporary (or a set-aside old output) of a dead process on this host."""
    m = _TEMP.match(name)
    if m is not None:
        return m["host"] == _host() and not _alive(int(m["pid"]))
    m = _OLD.match(name)
    return m is not None and not _alive(int(m["pid"]))


def clean_stale_temporaries(out: Path) -> list[Path]:
    """Remove dead processes' temporaries of ``out`` (beside it) and inside it (at any depth); returns
    what was removed. Only for the holder of out's lock: no live writer can be using them."""
    out = Path(out)
    removed: list[Path] = []
    beside = out.parent.glob(f".{glob_escape(out.name)}.*") if out.parent.is_dir() else iter(())
    inside = (p for p in out.rglob(".*") if p.name.endswith(".tmp") or ".old-" in p.name) if out.is_dir() else ()
    for p in [*beside, *inside]:
        if stale(p.name) and (p.exists() or p.is_symlink()):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def glob_escape(name: str) -> str:
    """A literal file name inside a glob pattern."""
    return re.sub(r"([*?\[])", r"[\1]", name)


def current_umask() -> int:
    """The process umask (read without changing it for longer than an instant)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write text to path atomically (os.replace of a sibling temp file); returns the path."""
    return atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write bytes to path atomically (os.replace of a sibling temp file); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.name), suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_png(path: str | Path, fig, dpi: int = 100) -> Path:  # type: ignore[no-untyped-def]
    """A matplotlib figure as a PNG at path, written atomically, then closed. No software or date in
    the file's metadata: the same figure gives the same bytes."""
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def new_output_dir(final: Path) -> Path:
    """A fresh temporary folder beside ``final`` (same file system, so the final rename is atomic)."""
    final = Path(final)
    parent = final.parent if str(final.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(final.name), suffix=".tmp", dir=parent))
    os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes 0700; the result is an ordinary folder
    return tmp


def commit_output_dir(tmp: Path, final: Path) -> Path:
    """Move the finished temporary folder to ``final``, replacing an older result there."""
    final = Path(final)
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.old-{os.getpid()}")
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return final


@contextmanager
def output_dir(final: str | Path) -> Iterator[Path]:
    """Write a result folder atomically: yields a temporary sibling folder that replaces ``final``
    when the block succeeds and is removed when it fails."""
    tmp = new_output_dir(Path(final))
    try:
        yield tmp
        commit_output_dir(tmp, Path(final))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
