"""``satpose calibrate``: fit a model's confidence on labelled images
(:mod:`satpose.inference.confidence`) and write its ``calibration.json``.

The model runs as ``satpose predict`` runs it (without any earlier calibration) on
every labelled image of the given datasets' split; each image's evidence and its
rotation error fit the logistic model, whose threshold flags at most ``max_false`` of
the poses within 10 deg. Calibrate on images of the kinds a user will meet (in-domain
and harder ones), never on the images that then measure the flag.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError


@dataclass(frozen=True)
class CalibrationResult:
    """The fitted calibration, where it was written, and the calibration curve."""

    calibration: object
    path: Path
    curve: dict
    figure: Path | None


def _evidence(loaded, data: Path, split: str | None, batch_size: int, progress: bool):
    """``(features (N, F), rotation errors (N,))`` of one dataset's labelled split."""
    from tqdm.auto import tqdm

    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.evaluation.evaluate import choose_split
    from satpose.inference.confidence import features
    from satpose.inference.pipeline import camera_for
    from satpose.metrics import rotation_error_deg
    from satpose.spacecraft import check_same_spacecraft, read_spacecraft

    ds = Dataset.open(data)
    spacecraft = read_spacecraft(loaded.source.folder)
    check_same_spacecraft(spacecraft, ds.spacecraft, what=str(data))
    sp = ds.split(choose_split(ds, split, None))
    labels = [lb for lb in sp.labels if lb.has_pose]
    if not labels:
        raise SatposeError(f"{data}: no labelled images in split {sp.name}")
    xs, errs = [], []
    for s in tqdm(
        range(0, len(labels), batch_size), desc=f"calibrate {data.name}", disable=not progress
    ):
        chunk = labels[s : s + batch_size]
        imgs = [read_gray(sp.image_path(lb)) for lb in chunk]
        res = loaded.pipeline.infer(imgs, ds.camera)
        cams = [camera_for(ds.camera, im.shape[1], im.shape[0]) for im in imgs]
        xs.append(features(res, cams, spacecraft))
        q_gt = np.stack([lb.q for lb in chunk])
        errs.append(np.nan_to_num(np.asarray(rotation_error_deg(res["q"], q_gt)), nan=180.0))
    return np.concatenate(xs), np.concatenate(errs)


def calibrate(
    model: str | Path,
    data: Sequence[Path],
    *,
    split: str | None = None,
    out: Path | None = None,
    max_false: float = 0.05,
    device: str = "cpu",
    batch_size: int = 16,
    progress: bool = True,
) -> CalibrationResult:
    """Fit ``model``'s confidence on the labelled ``split`` of each dataset in ``data``
    and write ``calibration.json`` (and ``calibration.png``, the calibration curve)
    into ``out``: by default the run or export folder itself; for a shipped model
    ``NAME-calibration/`` in the working folder (copy it into the model's folder to
    ship it)."""
    from dataclasses import replace

    from satpose.inference.confidence import cross_validated, fit, reliability
    from satpose.inference.load import load_pipeline

    if not 0.0 <= max_false < 1.0:
        raise SatposeError(f"--max-false {max_false}: a share in [0, 1)")
    loaded = load_pipeline(model, device=device, calibrated=False)
    out = loaded.source.calibration_dir if out is None else out
    parts = [_evidence(loaded, Path(d), split, batch_size, progress) for d in data]
    x, e_rot = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    try:
        cal = fit(x, e_rot, max_false=max_false)
    except ValueError as e:
        raise SatposeError(f"{', '.join(map(str, data))}: {e}") from None
    try:  # too few wrong or right poses to leave a part out: no out-of-sample figures
        cv_tpr, cv_fpr = cross_validated(x, e_rot, max_false=max_false)
        cal = replace(cal, cv_tpr=cv_tpr, cv_fpr=cv_fpr)
    except ValueError:
        pass
    Path(out).mkdir(parents=True, exist_ok=True)
    path = cal.save(Path(out))
    curve = reliability(cal.p_wrong(x), e_rot > cal.target_deg)
    return CalibrationResult(cal, path, curve, _figure(curve, cal, Path(out)))


def _figure(curve: dict, cal, out: Path) -> Path | None:
    """The calibration curve as ``calibration.png`` (None without matplotlib)."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return None
    fig = Figure(figsize=(4.5, 4))
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], color="0.7", lw=1, label="perfectly calibrated")
    ax.plot(curve["predicted"], curve["observed"], "o-", label="this model")
    for p, o, n in zip(curve["predicted"], curve["observed"], curve["count"], strict=True):
        ax.annotate(str(n), (p, o), textcoords="offset points", xytext=(4, -10), fontsize=7)
    ax.axvline(cal.threshold, color="tab:red", lw=1, ls="--", label="flag threshold")
    ax.set_xlabel(f"predicted P(rotation error > {cal.target_deg:g} deg)")
    ax.set_ylabel("observed share")
    ax.set_title(f"flags {cal.tpr:.0%} of wrong, {cal.fpr:.1%} of right poses", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    path = out / "calibration.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


__all__ = ["CalibrationResult", "calibrate"]
