"""The paper's result figures (Fig. 9-15, histograms, training curves) from a run's files.

Every ``fig_*`` function takes arrays read from ``per_image.csv`` / ``history.csv`` and
returns a matplotlib Figure made without pyplot (no backend is chosen, no display is
needed and no figure stays registered); :func:`png_bytes` turns one into PNG bytes for
embedding. matplotlib is imported inside the functions so that importing this module
stays cheap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from satpose.metrics import PerImage

if TYPE_CHECKING:
    from matplotlib.figure import Figure

AXIS_COLOURS = ("tab:blue", "tab:green", "tab:red")  # x, y, z as in the paper's Fig. 9-11
#: Top-face centre of Tango (body frame, m): the "head" point of Fig. 9; the body origin
#: (bottom-face interface point, the estimated translation r) is the "tail" of Fig. 10.
HEAD_POINT_BODY = np.array([0.0, 0.0, 0.3215])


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
    """Camera-frame position ``(N, 3)`` of one body point (the body origin when None);
    NaN where the pose is not finite (a diverged estimate)."""
    r = np.asarray(r, dtype=np.float64)
    if point_body is None:
        return r
    from satpose.geometry import transform_points

    q = np.asarray(q, dtype=np.float64)
    ok = np.isfinite(q).all(axis=-1) & np.isfinite(r).all(axis=-1)
    out = np.full(r.shape, np.nan)
    if ok.any():
        out[ok] = transform_points(np.atleast_2d(point_body), q[ok], r[ok])[:, 0, :]
    return out


def png_bytes(fig: Figure, dpi: int = 110) -> bytes:
    """Render a figure to PNG bytes (matplotlib's Agg renderer)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return buf.getvalue()


def _figure(
    ncols: int = 1, nrows: int = 1, size: tuple[float, float] = (7.0, 3.6)
) -> tuple[Figure, np.ndarray]:
    # a bare Figure, not pyplot: pyplot keeps every figure in process-wide state and
    # would need a backend chosen for the whole process
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(nrows, ncols, squeeze=False).ravel()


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
    p_gt = point_positions(t.block("q_gt")[sl], t.block("r_gt")[sl], point_body)
    p_est = point_positions(t.block("q_est")[sl], t.block("r_est")[sl], point_body)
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
    err = t.block("r_est")[sl] - t.block("r_gt")[sl]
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
    e = t["e_rot_deg"][sl]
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


def _band_plot(ax, b: Binned, colour: str, log: bool) -> None:
    """Mean line, 1-sigma band (light) and full range (lighter) of a binned value."""
    floor = _positive_floor(b.lo, b.mean) if log else -np.inf
    ax.fill_between(b.centre, np.maximum(b.lo, floor), b.hi, color=colour, alpha=0.12)
    ax.fill_between(
        b.centre, np.maximum(b.mean - b.std, floor), b.mean + b.std, color=colour, alpha=0.28
    )
    ax.plot(b.centre, np.maximum(b.mean, floor), "-o", ms=3, color=colour)


_BAND_LEGEND = ("full range", "1$\\sigma$", "mean")  # in the order _band_plot draws


def _distance_panel(
    ax,
    t: PerImage,
    column: str,
    n_bins: int,
    colour: str,
    labels: tuple[str, str, str],
    log_x: bool = False,
) -> None:
    """One panel of Fig. 13-15: ``column`` binned by true distance, log y axis.
    ``labels``: x label, y label, title."""
    _band_plot(ax, bin_by_distance(t["distance_m"], t[column], n_bins), colour, log=True)
    if log_x:
        ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set(xlabel=labels[0], ylabel=labels[1], title=labels[2])
    ax.grid(alpha=0.3, which="both")


def fig_errors_vs_distance(t: PerImage, n_bins: int = 10) -> Figure:
    """Fig. 13: SPEED score, translation and rotation error against distance (binned)."""
    fig, axes = _figure(ncols=3, size=(12.0, 3.6))
    panels = (
        ("score_speed", "SPEED score", "tab:blue"),
        ("e_t_m", "translation error (m)", "tab:green"),
        ("e_rot_deg", "rotation error (deg)", "navy"),
    )
    for ax, (column, name, colour) in zip(axes, panels, strict=True):
        _distance_panel(ax, t, column, n_bins, colour, ("true distance (m)", name, name))
    axes[0].legend(_BAND_LEGEND, fontsize="small")
    fig.suptitle("Score and errors over distance")
    return fig


def _fig_over_mean_distance(
    t: PerImage, column: str, n_bins: int, colour: str, labels: tuple[str, str], log_x: bool
) -> Figure:
    """Fig. 14 / 15: one value against the mean true distance of each bin;
    ``labels``: y label, title."""
    fig, (ax,) = _figure()
    xyt = ("mean true distance (m)", *labels)
    _distance_panel(ax, t, column, n_bins, colour, xyt, log_x=log_x)
    ax.legend(_BAND_LEGEND, fontsize="small")
    return fig


def fig_relative_distance_error(t: PerImage, n_bins: int = 10) -> Figure:
    """Fig. 14: relative distance error ||r_est - r_gt|| / ||r_gt|| vs mean true distance (log)."""
    labels = ("relative distance error", "Relative distance error over mean true distance")
    return _fig_over_mean_distance(t, "e_t_rel", n_bins, "tab:blue", labels, log_x=True)


def fig_relative_attitude_error(t: PerImage, n_bins: int = 10) -> Figure:
    """Fig. 15: error of the attitude relative to the camera (deg) vs mean true distance."""
    labels = ("relative attitude error (deg)", "Relative attitude error over mean true distance")
    return _fig_over_mean_distance(t, "e_rot_deg", n_bins, "tab:purple", labels, log_x=False)


def fig_histograms(t: PerImage) -> Figure:
    """Histograms of rotation, translation and relative translation errors and of IoU."""
    fig, axes = _figure(ncols=4, size=(13.0, 3.2))
    panels = (
        (t["e_rot_deg"], "rotation error (deg)"),
        (t["e_t_m"], "translation error (m)"),
        (t["e_t_rel"], "relative translation error"),
        (t["iou"], "IoU"),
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
    # a column without a finite value (the pose loss of a detector-only run) has nothing to plot
    skip |= {k for k, v in history.items() if not np.isfinite(np.asarray(v, float)).any()}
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
