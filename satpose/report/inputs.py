"""What a report reads from a run folder (docs/architecture.md): the evaluated split,
JSON and CSV files, the tuning study and the dataset images for the gallery."""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from satpose.errors import SatposeError
from satpose.fileio import read_json

if TYPE_CHECKING:
    from satpose.geometry import Camera

#: (filename -> image path or None) for the gallery.
Locate = Callable[[str], Path | None]


def eval_dir(run: Path, split: str | None, *, root: Path | None = None, model: str = "") -> Path:
    """``root/<split>`` (``root`` default ``run/eval``) holding ``per_image.csv``; with
    no split, the only one (or the first of test / validation / val in that order).
    Without one, the error gives the ``satpose evaluate`` command that writes it
    (:func:`evaluate_command`; ``model``: the run as the user named it)."""
    base = root if root is not None else run / "eval"
    if split is not None:
        d = base / split
        if not (d / "per_image.csv").is_file():
            hint = evaluate_command(run, split, model)
            raise SatposeError(f"{d / 'per_image.csv'}: not found (run `{hint}` first)")
        return d
    found = sorted(p.parent for p in base.rglob("per_image.csv")) if base.is_dir() else []
    if not found:
        hint = evaluate_command(run, None, model)
        raise SatposeError(f"{base}: no evaluated split (run `{hint}` first)")
    if len(found) == 1:
        return found[0]
    for pref in ("test", "validation", "val"):
        for d in found:
            if d.name == pref or d.name.endswith("_" + pref):
                return d
    return found[0]


def evaluate_command(run: Path, split: str | None, model: str = "") -> str:
    """The ``satpose evaluate RUN DATA --split SPLIT`` command that writes the results a
    report of ``run`` reads: DATA is the training set recorded in ``run/dataset.json``
    where that folder exists (else the word DATA); SPLIT is ``split`` (an evaluated
    folder's name, ``lightbox_test``, mapped back to its split, ``lightbox/test``), or
    the one ``satpose evaluate`` scores by default on that dataset (left out where the
    dataset is not at hand)."""
    import shlex

    root = _recorded_dataset(run)
    words = ["satpose", "evaluate", model or str(run), str(root) if root else "DATA"]
    name = _split_of(root, split) if root is not None else split
    if name is not None:
        words += ["--split", name]
    return shlex.join(words)


def _recorded_dataset(run: Path) -> Path | None:
    """The dataset folder named in ``run/dataset.json``, where it exists."""
    ds_json = run / "dataset.json"
    if not ds_json.is_file():
        return None
    try:
        path = read_json(ds_json).get("path")
    except (SatposeError, AttributeError):
        return None
    return Path(path) if isinstance(path, str) and path and Path(path).is_dir() else None


def _split_of(root: Path, split: str | None) -> str | None:
    """The split of dataset ``root`` that ``satpose evaluate`` writes to the folder
    ``split`` (``/`` written ``_``), or the one it scores by default; ``split`` as it is
    (None without one) where the dataset cannot be read."""
    from satpose.data import Dataset

    try:
        ds = Dataset.open(root)
        if split is None:
            from satpose.evaluation.evaluate import choose_split

            return choose_split(ds, None, None)
        names = {n.replace("/", "_"): n for n in ds.split_names()}
        return names.get(split, split)
    except (SatposeError, OSError, ValueError):
        return split


def read_history(path: str | Path) -> dict[str, np.ndarray]:
    """``history.csv`` as numeric columns (non-numeric columns are dropped)."""
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise SatposeError(f"{path}: cannot read ({e.strerror or e})") from e
    out: dict[str, np.ndarray] = {}
    if not rows:
        return out
    for name in rows[0]:
        try:
            out[name] = np.array(
                [float(r[name]) if r[name] not in ("", None) else math.nan for r in rows]
            )
        except ValueError:
            continue
    return out


def read_csv_table(path: Path, max_rows: int) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
    """Header and the first ``max_rows`` rows of a CSV file, as text."""
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return (), []
    header, body = tuple(rows[0]), [tuple(r) for r in rows[1 : 1 + max_rows]]
    return header, body


def find_study(run: Path, explicit: Path | None = None) -> Path | None:
    """The tuning study folder of ``run``: ``explicit`` if given; else a folder named in
    the run's config (``study`` / ``study_dir`` / ``tune.study_dir``), ``run/study``,
    the run itself or its parent when it holds ``trials.csv``; else None."""
    if explicit is not None:
        if not explicit.is_dir():
            raise SatposeError(f"{explicit}: study folder not found")
        return explicit
    candidates: list[Path] = []
    cfg = run / "config.yaml"
    if cfg.is_file():
        try:
            import yaml

            c = yaml.safe_load(cfg.read_text()) or {}
        except (OSError, ValueError):
            c = {}
        if isinstance(c, dict):
            tune = c.get("tune") if isinstance(c.get("tune"), dict) else {}
            for v in (c.get("study"), c.get("study_dir"), tune.get("study_dir"), tune.get("study")):
                if isinstance(v, str) and v:
                    p = Path(v)
                    candidates.append(p if p.is_absolute() else (run / p))
                    candidates.append(p)
    candidates += [run / "study", run, run.parent, run.parent.parent]
    for p in candidates:
        if (p / "trials.csv").is_file():
            return p
    return None


def image_source(
    run: Path, split: str, data: Path | None, evaluated: str | None = None
) -> tuple[Locate, Camera] | tuple[None, None]:
    """(function filename -> image path or None, camera) for the gallery; (None, None)
    when the dataset is not reachable. The dataset is ``data`` if given, else the one
    evaluated (``metrics.json``'s ``dataset``), else the training set (``dataset.json``)."""
    roots: list[Path] = [data] if data is not None else []
    if evaluated:
        roots.append(Path(evaluated))
    ds_json = run / "dataset.json"
    if ds_json.is_file():
        info = read_json(ds_json)
        for key in ("path", "root"):
            if isinstance(info.get(key), str):
                roots.append(Path(info[key]))
    from satpose.data import Dataset

    for root in roots:
        if not root.is_absolute() and not root.exists():
            root = run / root
        if not root.is_dir():
            continue
        try:
            ds = Dataset.open(root)
            sp = ds.split(split)
        except SatposeError:
            continue
        by_name = {lab.filename: lab for lab in sp.labels}

        def locate(filename: str, sp=sp, by_name=by_name) -> Path | None:
            lab = by_name.get(filename)
            if lab is None:
                return None
            p = sp.image_path(lab)
            return p if p.is_file() else None

        return locate, ds.camera
    return None, None
