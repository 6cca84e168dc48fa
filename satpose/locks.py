"""One writer per folder: a run folder being trained, a dataset being rendered.

A lock is an operating-system file lock (the ``filelock`` package: ``flock`` on Unix,
so a process killed even with SIGKILL lets go of it at once) on
``FOLDER/.satpose-lock/PART.lock``. Its holder's pid, host, command and start time are
written beside it, in ``PART.json``, once the lock is held (not into the lock file
itself, which another process's attempt may truncate), so a second writer is refused
with a :class:`FolderLocked` error that names the process holding the folder.

Parts let writers that do not overlap share a folder: the shards ``K/N`` of one render
each hold their own part and refuse only the whole render and shards of another ``N``.
"""

from __future__ import annotations

import functools
import inspect
import json
import os
import socket
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

from satpose.errors import SatposeError
from satpose.redact import redact

LOCK_DIR = ".satpose-lock"

F = TypeVar("F", bound=Callable[..., Any])


class FolderLocked(SatposeError):
    """Another process is writing the folder."""


def entries(folder: Path) -> list[Path]:
    """The folder's entries, less its lock folder (an emptiness check ignores it)."""
    return [p for p in Path(folder).iterdir() if p.name != LOCK_DIR]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by another user
        return True
    return True


def holder(lock_dir: Path, part: str) -> str:
    """Who holds ``part``: ``pid N on HOST, since TIME: COMMAND`` from its record."""
    try:
        rec = json.loads((lock_dir / f"{part}.json").read_text(encoding="utf-8"))
        pid, host = int(rec["pid"]), str(rec["host"])
    except (OSError, ValueError, KeyError, TypeError):
        return "another process (it has not recorded itself yet)"
    if host == socket.gethostname() and not _alive(pid):
        return "another process (it has not recorded itself yet)"  # an earlier holder's record
    return f"pid {pid} on {host}, since {rec.get('started', '?')}: {rec.get('command', '?')}"


class _Held:
    """One held part: the filelock and its record."""

    def __init__(self, lock_dir: Path, part: str) -> None:
        from filelock import FileLock

        self.dir, self.part = lock_dir, part
        self.lock = FileLock(str(lock_dir / f"{part}.lock"))

    def try_acquire(self) -> bool:
        from filelock import Timeout

        try:
            self.lock.acquire(timeout=0)
        except Timeout:
            return False
        return True

    def record(self) -> None:
        from satpose.fileio import atomic_write_text

        rec = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
            "command": redact(" ".join([Path(sys.argv[0]).name, *sys.argv[1:]])),
        }
        atomic_write_text(self.dir / f"{self.part}.json", json.dumps(rec) + "\n")

    def release(self) -> None:
        (self.dir / f"{self.part}.json").unlink(missing_ok=True)
        self.lock.release()


def _refusal(folder: Path, what: str, lock_dir: Path, part: str) -> FolderLocked:
    return FolderLocked(
        f"{folder}: another process is {what} it ({holder(lock_dir, part)}); "
        "wait for it to end or stop it, then run again"
    )


@contextmanager
def folder_lock(
    folder: Path,
    what: str,
    *,
    part: str = "all",
    shares_with: Callable[[str], bool] = lambda _: False,
) -> Iterator[None]:
    """Hold ``folder``'s lock ``part`` meanwhile (the folder is created if needed);
    :class:`FolderLocked` names the holder when another process has it, or has another
    part that ``shares_with(part_name)`` does not allow. ``what`` says what the holder
    does, e.g. ``"training into"``."""
    folder = Path(folder)
    lock_dir = folder / LOCK_DIR
    lock_dir.mkdir(parents=True, exist_ok=True)
    own = _Held(lock_dir, part)
    if not own.try_acquire():
        raise _refusal(folder, what, lock_dir, part)
    try:
        for other in sorted(lock_dir.glob("*.lock")):
            name = other.stem
            if name == part or shares_with(name):
                continue
            probe = _Held(lock_dir, name)
            if not probe.try_acquire():
                raise _refusal(folder, what, lock_dir, name)
            probe.lock.release()
        own.record()
    except BaseException:
        own.lock.release()
        raise
    try:
        yield
    finally:
        own.release()


def shard_part(shard: tuple[int, int] | None) -> str:
    """The lock part of a render shard ``(k, n)``; ``"all"`` for a whole render."""
    return "all" if shard is None else f"shard-{int(shard[0])}-of-{int(shard[1])}"


def _shards_share(part: str) -> Callable[[str], bool]:
    """Shards of one ``N`` share the dataset; anything else does not."""
    if part == "all":
        return lambda _: False
    n = part.rsplit("-", 1)[-1]
    return lambda other: other.startswith("shard-") and other.rsplit("-", 1)[-1] == n


def dataset_lock(out: Path, shard: tuple[int, int] | None = None):  # noqa: ANN201
    """Hold dataset ``out``'s render lock (shard ``(k, n)``'s part when given)."""
    part = shard_part(shard)
    return folder_lock(out, "rendering", part=part, shares_with=_shards_share(part))


def locked_dataset(render: F) -> F:
    """Decorate ``render(out, ..., shard=...)``: it holds ``out``'s lock while it runs
    (its shard's part when given), so a second render into the same dataset is
    refused instead of interleaved."""
    sig = inspect.signature(render)

    @functools.wraps(render)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        out = Path(bound.arguments["out"])
        if out.exists() and not out.is_dir():
            return render(*args, **kwargs)  # the render names the problem itself
        with dataset_lock(out, bound.arguments.get("shard")):
            return render(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


__all__ = [
    "LOCK_DIR",
    "FolderLocked",
    "dataset_lock",
    "entries",
    "folder_lock",
    "locked_dataset",
    "shard_part",
]
