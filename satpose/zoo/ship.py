"""Make a shipped model from a run folder (for the project's maintainers; the command
is ``satpose ship``, :mod:`satpose.cli.ship`):

    satpose ship RUN NAME --data "..." --command "..." [--commands FILE]
        [--metrics M.json] [--detector-from RUN2] [--dest DIR]

copies the run's best networks and records (``spacecraft.json`` among them: Tango for a
run without one) into ``satpose/zoo/NAME/`` (or ``--dest``) and writes ``card.json``:
the spacecraft (name, keypoint count, identity), how the model was made (data,
command, steps, wall time), the exact command lines that made it (``commands``, a
list: a training script can be checked against it, :func:`missing_commands`) and the
Table II numbers of
``--metrics`` (a ``metrics.json`` of ``satpose evaluate``). ``--detector-from`` takes
the detector, with its config section, from another run (one that trained the
detector alone, ``optim.pose_every: 0``) of the same spacecraft.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from satpose import zoo
from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text, read_json, read_text
from satpose.spacecraft import (
    Spacecraft,
    check_same_spacecraft,
    read_spacecraft,
    write_spacecraft,
)
from satpose.zoo import CARD

FILES = (
    "config.yaml",
    "detector.safetensors",
    "pose.safetensors",
    "train_histogram.json",
    "calibration.json",
)


def metric_lines(metrics: dict) -> dict[str, str]:
    """The card's accuracy lines from a ``metrics.json`` (one per pose method)."""
    where = f"{metrics.get('n')} images of {Path(str(metrics.get('dataset', ''))).name}"
    out = {"evaluated on": f"{where} ({metrics.get('split', '')})"}
    t2 = metrics.get("table2", {})
    out["IoU mean / median"] = f"{t2.get('mean_iou')} / {t2.get('median_iou')}"
    for name, s in (metrics.get("methods") or {"reported": metrics}).items():
        t = s["table2"]
        out[f"{name}: median rotation error (deg)"] = str(t.get("median_rot_deg"))
        out[f"{name}: mean rotation error (deg)"] = str(t.get("mean_rot_deg"))
        out[f"{name}: mean / median translation error (m)"] = (
            f"{t.get('mean_t_m')} / {t.get('median_t_m')}"
        )
        out[f"{name}: median relative translation error"] = str(s.get("median_t_rel"))
        out[f"{name}: share of rotation errors over 90 deg"] = str(s.get("share_rot_over_90"))
        if "n_found" in s:  # keypoints + PnP: its numbers are over these images
            out[f"{name}: images with a PnP pose"] = f"{s['n_found']} of {s['n_images']}"
    return out


def _check_run(run: Path, needs: tuple[str, ...] = FILES[:3]) -> None:
    missing = [f for f in needs if not (run / f).is_file()]
    if missing:
        raise SatposeError(f"{run}: not a finished run folder (missing {', '.join(missing)})")


def _with_detector_of(run: Path, other: Path) -> str:
    """``run``'s config with the detector section (network and inference settings) of
    ``other``'s, as YAML."""
    from satpose.config import load_config

    cfg, det = (load_config(r / "config.yaml") for r in (run, other))
    model = cfg.model.model_copy(update={"detector": det.model.detector})
    return cfg.model_copy(update={"model": model}).to_yaml()


def ship(
    run: Path,
    name: str,
    card: dict,
    *,
    dest: Path | None = None,
    detector_from: Path | None = None,
) -> Path:
    """Copy ``run``'s networks and records to the shipped model ``name``; returns its
    folder. ``card`` holds ``summary``, ``data``, ``command`` and optionally
    ``metrics`` (a ``metrics.json`` dict, turned into readable lines).
    ``detector_from``: a run whose detector, with its section of the config, replaces
    ``run``'s. ``card["commands"]``, when given, is the list of the exact command
    lines that made the model (:func:`read_commands`)."""
    run = Path(run)
    _check_card(card)
    folder = Path(dest) if dest is not None else zoo.ZOO_DIR / name  # looked up now
    det_run = run if detector_from is None else Path(detector_from)
    if det_run == run:
        _check_run(run)
    else:  # each run needs only what it gives
        _check_run(run, ("config.yaml", "pose.safetensors"))
        _check_run(det_run, ("config.yaml", "detector.safetensors"))
    spacecraft = read_spacecraft(run)
    check_same_spacecraft(spacecraft, read_spacecraft(det_run), what=f"{det_run}")
    folder.mkdir(parents=True, exist_ok=True)
    write_spacecraft(folder, spacecraft)
    for f in FILES:
        source = det_run if f == "detector.safetensors" else run
        if (source / f).is_file():
            shutil.copyfile(source / f, folder / f)
    if det_run != run:
        atomic_write_text(folder / "config.yaml", _with_detector_of(run, det_run))
    record = read_json(run / "dataset.json")
    # the training data's own path is of the machine that trained: not shipped
    record["path"] = Path(str(record.get("path", ""))).name
    atomic_write_text(folder / "dataset.json", _json(record))
    full = dict(card)
    full.setdefault("spacecraft", spacecraft_entry(spacecraft))
    sources = {"training": run} | ({"detector training": det_run} if det_run != run else {})
    for key, source in sources.items():
        line = _training_line(source)
        if line:
            full.setdefault(key, line)
    if "metrics" in full and isinstance(full["metrics"], dict) and "table2" in full["metrics"]:
        full["metrics"] = metric_lines(full["metrics"])
    atomic_write_text(folder / CARD, _json(full))
    return folder


def spacecraft_entry(spacecraft: Spacecraft) -> dict:
    """The card's ``spacecraft`` entry: name, keypoint count and identity."""
    return {
        "name": spacecraft.name,
        "keypoints": spacecraft.n_keypoints,
        "identity": spacecraft.identity,
    }


def _training_line(run: Path) -> str:
    """``"N validations, S steps, T s"`` from a run's ``history.csv`` (its ``step`` and
    ``time_s`` columns; "" without one)."""
    import csv

    history = run / "history.csv"
    rows = list(csv.DictReader(history.open())) if history.is_file() else []
    if not rows:
        return ""
    return f"{len(rows)} validations, {rows[-1].get('step')} steps, {rows[-1].get('time_s')} s"


def _json(d: dict) -> str:
    import json

    return json.dumps(d, indent=2) + "\n"


def _check_card(card: dict) -> None:
    """A one-line SatposeError for a card whose ``commands`` is not a list of lines."""
    commands = card.get("commands")
    if commands is None:
        return
    if not isinstance(commands, list) or not all(
        isinstance(c, str) and c.strip() and "\n" not in c for c in commands
    ):
        raise SatposeError("card: `commands` must be a list of command lines (one per item)")


def read_commands(path: Path) -> list[str]:
    """The command lines of a text file as written, one a line (a line ending in ``\\``
    goes on on the next), blank lines and ``#`` comments left out."""
    return [c for c in _logical_lines(read_text(Path(path))) if not c.startswith("#")]


def _logical_lines(text: str) -> list[str]:
    """The non-empty lines of ``text``, stripped, shell line continuations joined."""
    text = re.sub(r"[ \t]*\\\r?\n[ \t]*", " ", text)
    return [line.strip() for line in text.splitlines() if line.strip()]


def missing_commands(card: dict, script: str) -> list[str]:
    """The card's ``commands`` that do not appear in ``script`` (a training script's
    text), runs of spaces and shell line continuations aside."""
    text = "\n".join(" ".join(line.split()) for line in _logical_lines(script))
    return [c for c in card.get("commands", []) if " ".join(c.split()) not in text]


if __name__ == "__main__":
    raise SystemExit("error: this is now `satpose ship` (satpose ship --help)")
