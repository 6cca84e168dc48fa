"""Safe file writing and reading shared by every stage.

Every file satpose writes goes through :func:`atomic_path`: a temporary file in the
same folder, renamed over the target only once it is complete, so a kill never
leaves a half-written image, label file, checkpoint or report behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from satpose.errors import SatposeError


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``.

    Parent folders are created. On an exception the temporary file is removed and
    ``path`` is left as it was. The file gets the usual permissions (0o666 less the
    umask), unlike :func:`tempfile.mkstemp`'s 0o600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 ``text`` with ``\\n`` line ends to ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)


def read_text(path: str | Path) -> str:
    """UTF-8 text of ``path``; SatposeError("path: reason") when it cannot be read."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError as e:
        raise SatposeError(f"{path}: cannot read (file not found)") from e
    except (OSError, UnicodeDecodeError) as e:
        raise SatposeError(f"{path}: cannot read ({e})") from e


def read_json(path: str | Path) -> Any:
    """Parsed JSON of ``path``; SatposeError("path: reason") when it cannot be read."""
    path = Path(path)
    text = read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise SatposeError(f"{path}: not valid JSON ({e})") from e


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes, as hex (how datasets record a mesh or poses file)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
