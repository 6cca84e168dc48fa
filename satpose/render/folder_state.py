"""The state a render keeps in its folder: the manifest of its parameters
(``OUT/.render/manifest.json``), the check that a folder may be rendered into, and
the clean-up of temporary files a killed run left behind."""

from __future__ import annotations

import json
from pathlib import Path

from satpose.data.layout import split_paths
from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text
from satpose.locks import entries

STATE_DIR = ".render"
MANIFEST = "manifest.json"


def read_manifest(state: Path) -> dict | None:
    """The manifest at ``state``, or None when it is missing or unreadable."""
    try:
        return json.loads(state.read_text())
    except (OSError, ValueError):
        return None


def prepare(root: Path, manifest: dict, overwrite: bool) -> None:
    """Refuse a non-empty folder that is not this same render (unless ``overwrite``,
    which also drops the parts of an earlier render with other parameters)."""
    state = root / STATE_DIR / MANIFEST
    if root.exists() and not root.is_dir():
        raise SatposeError(f"{root}: exists and is not a directory")
    # the backgrounds of ``--backgrounds`` (their own folder) may come first
    if root.is_dir() and [p for p in entries(root) if p.name != "backgrounds"]:
        same = state.is_file() and read_manifest(state) == manifest
        if not same and not overwrite:
            old = read_manifest(state) if state.is_file() else None
            if old is not None and old.get("format") != manifest["format"]:
                raise SatposeError(
                    f"{root}: holds a render by an older renderer (format {old.get('format')}, "
                    f"now {manifest['format']}: other pixels for the same seed); render into "
                    "a new folder, or pass --overwrite to render everything again"
                )
            if state.is_file():
                raise SatposeError(
                    f"{root}: holds a render with other parameters ({state}); "
                    "pass --overwrite to render into it anyway"
                )
            raise SatposeError(
                f"{root}: directory is not empty; pass --overwrite to render into it"
            )
        if not same:
            import shutil

            shutil.rmtree(root / STATE_DIR / "parts", ignore_errors=True)
    atomic_write_text(state, json.dumps(manifest, indent=1) + "\n")


def remove_stale_temporaries(root: Path, layout: str, splits: list[str]) -> None:
    """Delete the temporary files a killed run left behind (``.NAME.XXXX.tmp``).

    Only files older than a minute: another shard writing into the same folder
    holds its temporaries for milliseconds, and those must stay."""
    import time

    cutoff = time.time() - 60.0
    dirs = {root / STATE_DIR / "parts" / split for split in splits}
    for split in splits:
        paths = split_paths(root, layout, split)  # type: ignore[arg-type]
        dirs |= {paths.image_dir, paths.mask_dir}
    for d in dirs:
        if d.is_dir():
            for f in d.glob(".*.tmp"):
                try:
                    if f.stat().st_mtime < cutoff:
                        f.unlink()
                except FileNotFoundError:
                    pass


__all__ = ["MANIFEST", "STATE_DIR", "prepare", "read_manifest", "remove_stale_temporaries"]
