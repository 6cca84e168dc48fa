"""The paper's result figures (Fig. 9-15, histograms, training curves) from a run's files.

Every ``fig_*`` function takes arrays read from ``per_image.csv`` / ``history.csv`` and
returns a matplotlib Figure (Agg, no display needed); :func:`png_bytes` turns one into
PNG bytes for embedding. matplotlib is imported inside the functions so that importing
this module stays cheap.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from satpose.errors import SatposeError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Columns of ``per_image.csv`` (docs/architecture.md), in order.
PER_IMAGE_COLUMNS: tuple[str, ...] = (
    "filename",
    "qw_gt", "qx_gt", "qy_gt", "qz_gt", "rx_gt", "ry_gt", "rz_gt",
    "qw_est", "qx_est", "qy_est", "qz_est", "rx_est", "ry_est", "rz_est",
    "box_gt_x0", "box_gt_y0", "box_gt_x1", "box_gt_y1",
    "box_est_x0", "box_est_y0", "box_est_x1", "box_est_y1",
    "iou", "e_rot_deg", "e_t_m", "e_t_rel", "score_speed", "score_speedplus", "distance_m",
)  # fmt: skip

AXIS_COLOURS = ("tab:blue", "tab:green", "tab:red")  # x, y, z as in the paper's Fig. 9-11
#: Top-face centre of Tango (body frame, m): the "head" point of Fig. 9; the body origin
#: (bottom-face interface point, the estimated translation r) is the "tail" of Fig. 10.
HEAD_POINT_BODY = np.array([0.0, 0.0, 0.3215])


@dataclass(frozen=True)
class PerImage:
    """One evaluated split, column arrays of ``per_image.csv`` (N rows)."""

    filename: tuple[str, ...]
    q_gt: np.ndarray  # (N, 4)
    r_gt: np.ndarray  # (N, 3)
    q_est: np.ndarray
    r_est: np.ndarray
    box_gt: np.ndarray  # (N, 4)
    box_est: np.ndarray
    iou: np.ndarray  # (N,)
    e_rot_deg: np.ndarray
    e_t_m: np.ndarray
    e_t_rel: np.ndarray
    score_speed: np.ndarray
    score_speedplus: np.ndarray
    distance_m: np.ndarray

    def __len__(self) -> int:
        return len(self.filename)

    @classmethod
    def read(cls, path: str | Path) -> PerImage:
        """Read ``per_image.csv``; a missing column or a non-number is a SatposeError."""
        path = Path(path)
        try:
            with path.open(newline="") as f:
                rows = list(csv.DictReader(f))
                header = rows[0].keys() if rows else []
        except OSError as e:
            raise SatposeError(f"{path}: cannot read ({e.strerror or e})") from e
        if not rows:
            raise SatposeError(f"{path}: no rows")
        missing = [c for c in PER_IMAGE_COLUMNS if c not in header]
        if missing:
            raise SatposeError(f"{path}: missing column(s) {', '.join(missing)}")

        def col(*names: str) -> np.ndarray:
            out = np.empty((len(rows), len(names)))
            for i, row in enumerate(rows):
                for j, name in enumerate(names):
                    v = (row[name] or "").strip()
                    try:
                        out[i, j] = float(v) if v else math.nan
                    except ValueError as e:
                        raise SatposeError(
                            f"{path}: row {i + 2}, column {name}: not a number ({v!r})"
                        ) from e
            return out if len(names) > 1 else out[:, 0]

        return cls(
            filename=tuple(r["filename"] for r in rows),
            q_gt=col("qw_gt", "qx_gt", "qy_gt", "qz_gt"),
            r_gt=col("rx_gt", "ry_gt", "rz_gt"),
            q_est=col("qw_est", "qx_est", "qy_est", "qz_est"),
            r_est=col("rx_est", "ry_est", "rz_est"),
            box_gt=col("box_gt_x0", "box_gt_y0", "box_gt_x1", "box_gt_y1"),
            box_est=col("box_est_x0", "box_est_y0", "box_est_x1", "box_est_y1"),
            iou=col("iou"),
            e_rot_deg=col("e_rot_deg"),
            e_t_m=col("e_t_m"),
            e_t_rel=col("e_t_rel"),
            score_speed=col("score_speed"),
            score_speedplus=col("score_speedplus"),
            distance_m=col("distance_m"),
        )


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


@dataclass(frozen=True)
class Binned:
    """Per-bin statistics of a value against distance (bins without samples dropped)."""

    centre: np.ndarray  # mean true distance of the samples in the bin
    mean: np.ndarray
    std: np.ndarray
    lo: np.ndarray  # min
    hi: np.ndarray  # max
    count: np.ndarray


def bin_by_distance(distance: np.ndarray, values: np.ndarray, n_bins: int = 10) -> Binned:
    """Equal-width distance bins over the observed range; NaN values are ignored.

    ``centre`` is the mean true distance of each bin's samples (the x of Fig. 13-15),
    ``std`` the population standard deviation (1-sigma band).
    """
    d = np.asarray(distance, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(d) & np.isfinite(v)
    d, v = d[ok], v[ok]
    if d.size == 0:
        e = np.empty(0)
        return Binned(e, e, e, e, e, np.empty(0, dtype=int))
    edges = np.linspace(d.min(), d.max(), max(1, n_bins) + 1)
    idx = np.clip(np.searchsorted(edges, d, side="right") - 1, 0, len(edges) - 2)
    stats = []
    for b in range(len(edges) - 1):
        sel = idx == b
        if sel.any():
            x = v[sel]
            stats.append((d[sel].mean(), x.mean(), x.std(), x.min(), x.max(), sel.sum()))
    c, m, s, lo, hi, n = (np.array(t) for t in zip(*stats, strict=True))
    return Binned(c, m, s, lo, hi, n.astype(int))


def point_positions(
    q: np.ndarray, r: np.ndarray, point_body: np.ndarray | None = None
) -> np.ndarray:
    """Camera-frame position ``(N, 3)`` of one body point (the body origin when None)."""
    if point_body is None:
        return np.asarray(r, dtype=np.float64)
    from satpose.geometry import transform_points

    return transform_points(np.atleast_2d(point_body), q, r)[:, 0, :]


def png_bytes(fig: Figure, dpi: int = 110) -> bytes:
    """Render a figure to PNG bytes and close it."""
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _figure(ncols: int = 1, nrows: int = 1, size: tuple[float, float] = (7.0, 3.6)):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, ncols, figsize=size, squeeze=False, layout="constrained")
    return fig, axes.ravel()


def _sample_slice(n: int, max_samples: int) -> tuple[slice, str]:
    if n <= max_samples:
        return slice(0, n), ""
    return slice(0, max_samples), f" (first {max_samples} of {n})"


def fig_position_over_samples(
    t: PerImage, point_body: np.ndarray | None, title: str, max_samples: int = 150
) -> Figure:
    """Fig. 9 / 10: true (solid) and estimated (dashed) position per axis over samples,
    one panel per axis (x, y, z in blue, green, red)."""
    sl, note = _sample_slice(len(t), max_samples)
    p_gt = point_positions(t.q_gt[sl], t.r_gt[sl], point_body)
    p_est = point_positions(t.q_est[sl], t.r_est[sl], point_body)
    fig, axes = _figure(nrows=3, size=(7.0, 5.4))
    x = np.arange(p_gt.shape[0])
    for k, (ax, name, colour) in enumerate(zip(axes, "XYZ", AXIS_COLOURS, strict=True)):
        ax.plot(x, p_gt[:, k], "-", color=colour, lw=1.2, label="true")
        ax.plot(x, p_est[:, k], "--", color="k", lw=0.9, alpha=0.8, label="estimated")
        ax.set_ylabel(f"{name} (m)")
        ax.grid(alpha=0.3)
        if k < 2:
            ax.tick_params(labelbottom=False)
    axes[0].legend(ncol=2, fontsize="small", loc="upper right")
    axes[2].set_xlabel("sample")
    axes[0].set_title(title + note)
    return fig


def fig_position_error(t: PerImage, max_samples: int = 150) -> Figure:
    """Fig. 11: position error (estimated - true) of the body origin per axis over samples."""
    sl, note = _sample_slice(len(t), max_samples)
    err = t.r_est[sl] - t.r_gt[sl]
    fig, (ax,) = _figure()
    x = np.arange(err.shape[0])
    for k, (name, colour) in enumerate(zip("XYZ", AXIS_COLOURS, strict=True)):
        ax.plot(x, err[:, k], "-", color=colour, label=name)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set(xlabel="sample", ylabel="position error (m)", title="Position error" + note)
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3)
    return fig


def fig_attitude_error(t: PerImage, max_samples: int = 150) -> Figure:
    """Fig. 12: attitude error (deg) over samples."""
    sl, note = _sample_slice(len(t), max_samples)
    e = t.e_rot_deg[sl]
    fig, (ax,) = _figure()
    ax.plot(np.arange(e.size), e, "-o", ms=3, color="tab:purple")
    ax.set(xlabel="sample", ylabel="attitude error (deg)", title="Attitude error" + note)
    ax.grid(alpha=0.3)
    return fig


def _positive_floor(*arrays: np.ndarray) -> float:
    """Where a log-scale band is cut off below: half the smallest positive value shown
    (a mean - sigma at or below zero cannot be drawn on a log axis)."""
    vals = np.concatenate([np.ravel(a) for a in arrays])
    vals = vals[np.isfinite(vals) & (vals > 0)]
    return 0.5 * float(vals.min()) if vals.size else 1e-12


def _band_plot(ax, b: Binned, colour: str, label: str, log: bool) -> None:
    """Mean line, 1-sigma band (light) and full range (lighter) of a binned value."""
    floor = _positive_floor(b.lo, b.mean) if log else -np.inf
    ax.fill_between(
        b.centre,
        np.maximum(b.lo, floor),
        b.hi,
        color=colour,
        alpha=0.12,
        label=f"{label}: full range",
    )
    ax.fill_between(
        b.centre,
        np.maximum(b.mean - b.std, floor),
        b.mean + b.std,
        color=colour,
        alpha=0.28,
        label=f"{label}: 1$\\sigma$",
    )
    ax.plot(b.centre, np.maximum(b.mean, floor), "-o", ms=3, color=colour, label=f"{label}: mean")


def fig_errors_vs_distance(t: PerImage, n_bins: int = 10) -> Figure:
    """Fig. 13: SPEED score, translation and rotation error against distance (binned)."""
    fig, axes = _figure(ncols=3, size=(12.0, 3.6))
    panels = (
        (t.score_speed, "SPEED score", "tab:blue"),
        (t.e_t_m, "translation error (m)", "tab:green"),
        (t.e_rot_deg, "rotation error (deg)", "navy"),
    )
    for ax, (v, name, colour) in zip(axes, panels, strict=True):
        _band_plot(ax, bin_by_distance(t.distance_m, v, n_bins), colour, "", log=True)
        ax.set_yscale("log")
        ax.set(xlabel="true distance (m)", ylabel=name, title=name)
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(["full range", "1$\\sigma$", "mean"], fontsize="small")
    fig.suptitle("Score and errors over distance")
    return fig


def fig_relative_distance_error(t: PerImage, n_bins: int = 10) -> Figure:
    """Fig. 14: relative distance error ||r_est - r_gt|| / ||r_gt|| vs mean true distance (log)."""
    fig, (ax,) = _figure()
    _band_plot(ax, bin_by_distance(t.distance_m, t.e_t_rel, n_bins), "tab:blue", "", log=True)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set(
        xlabel="mean true distance (m)",
        ylabel="relative distance error",
        title="Relative distance error over mean true distance",
    )
    ax.legend(["full range", "1$\\sigma$", "mean"], fontsize="small")
    ax.grid(alpha=0.3, which="both")
    return fig


def fig_relative_attitude_error(t: PerImage, n_bins: int = 10) -> Figure:
    """Fig. 15: error of the attitude relative to the camera (deg) vs mean true distance."""
    fig, (ax,) = _figure()
    _band_plot(ax, bin_by_distance(t.distance_m, t.e_rot_deg, n_bins), "tab:purple", "", True)
    ax.set_yscale("log")
    ax.set(
        xlabel="mean true distance (m)",
        ylabel="relative attitude error (deg)",
        title="Relative attitude error over mean true distance",
    )
    ax.legend(["full range", "1$\\sigma$", "mean"], fontsize="small")
    ax.grid(alpha=0.3, which="both")
    return fig


def fig_histograms(t: PerImage) -> Figure:
    """Histograms of rotation, translation and relative translation errors and of IoU."""
    fig, axes = _figure(ncols=4, size=(13.0, 3.2))
    panels = (
        (t.e_rot_deg, "rotation error (deg)"),
        (t.e_t_m, "translation error (m)"),
        (t.e_t_rel, "relative translation error"),
        (t.iou, "IoU"),
    )
    for ax, (v, name) in zip(axes, panels, strict=True):
        v = v[np.isfinite(v)]
        ax.hist(v, bins=min(40, max(5, v.size // 5)), color="tab:gray", edgecolor="white")
        if v.size:
            ax.axvline(np.median(v), color="tab:red", lw=1, label=f"median {np.median(v):.4g}")
            ax.legend(fontsize="small")
        ax.set(xlabel=name, ylabel="images")
    return fig


def fig_training_curves(history: dict[str, np.ndarray]) -> Figure:
    """Losses (log scale) and every other numeric column of ``history.csv`` over epochs."""
    x_name = next((k for k in ("epoch", "step") if k in history), None)
    n = len(next(iter(history.values()))) if history else 0
    x = history[x_name] if x_name else np.arange(n)
    skip = {x_name, "time", "time_s", "seconds", "wall_s", "lr"}
    losses = [k for k in history if "loss" in k and k not in skip]
    others = [k for k in history if k not in skip and k not in losses]
    panels = [losses] if losses else []
    panels += [[k] for k in others]
    panels = panels[:6] or [[]]
    fig, axes = _figure(ncols=len(panels), size=(3.6 * len(panels) + 1, 3.2))
    for ax, keys in zip(axes, panels, strict=True):
        for k in keys:
            ax.plot(x, history[k], "-o", ms=3, label=k)
        if keys and keys is losses:
            if all(np.nanmin(history[k]) > 0 for k in keys):
                ax.set_yscale("log")
            ax.set_title("losses")
            ax.legend(fontsize="small")
        elif keys:
            ax.set_title(keys[0])
        ax.set_xlabel(x_name or "epoch")
        ax.grid(alpha=0.3)
    return fig
