"""The paper's Table II (mean / median IoU, rotation and translation error): its
columns, the paper's published rows, and the text forms of a summary's Table II and
of its groups (by background, by object size)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, NamedTuple


class Table2Column(NamedTuple):
    """One Table II column: key in ``summary["table2"]``, header as in the paper,
    label for the terminal list (:func:`table2_text`), decimals shown."""

    key: str
    header: str
    label: str
    decimals: int = 4


TABLE2_COLUMNS: tuple[Table2Column, ...] = (
    Table2Column("mean_iou", "Mean IoU", "mean IoU"),
    Table2Column("median_iou", "Median IoU", "median IoU"),
    Table2Column("mean_rot_deg", "Mean e_R (deg)", "mean rotation error (deg)"),
    Table2Column("median_rot_deg", "Median e_R (deg)", "median rotation error (deg)"),
    Table2Column("mean_t_m", "Mean e_T (m)", "mean translation error (m)"),
    Table2Column("median_t_m", "Median e_T (m)", "median translation error (m)"),
)
TABLE2_HEADER: tuple[str, ...] = ("Method", *(c.header for c in TABLE2_COLUMNS))
SCORE_DECIMALS = 5


def _table2_row(*values: float | None) -> dict[str, float | None]:
    return dict(zip((c.key for c in TABLE2_COLUMNS), values, strict=True))


#: The paper's Table II rows, for side-by-side reports (None: not reported).
PAPER_TABLE2: dict[str, dict[str, float | None]] = {
    "SPN": _table2_row(0.8582, 0.8908, 8.4254, 7.0689, 0.2937, 0.1803),
    "HRNet+PE": _table2_row(0.9534, 0.9634, 0.7277, 0.5214, 0.0359, 0.0147),
    "URSONet": _table2_row(None, None, 3.1036, 2.6205, 2.1890, 1.2718),
    "Proposed (paper)": _table2_row(0.9610, 0.9727, 0.6812, 0.5027, 0.0320, 0.0144),
}


def format_number(value: Any, decimals: int = 4) -> str:
    """``value`` with ``decimals`` decimals; ``-`` when it has none (None, NaN, inf)."""
    if value is None or not math.isfinite(float(value)):
        return "-"
    return f"{float(value):.{decimals}f}"


def table2_rows(
    entries: Iterable[tuple[str, Mapping[str, float | None]]],
) -> list[tuple[str, ...]]:
    """Table II cells (under :data:`TABLE2_HEADER`) of ``(method, table2 values)`` pairs."""
    return [
        (name, *(format_number(vals.get(c.key), c.decimals) for c in TABLE2_COLUMNS))
        for name, vals in entries
    ]


#: Row names of the pose methods of :func:`satpose.inference.decode.decode_outputs`.
METHOD_NAMES = {
    "transformer": "dual transformer",
    "keypoints": "keypoints + PnP",
    "fused": "fused",
}


def method_entries(
    summary: Mapping[str, Any], method: str = "satpose"
) -> list[tuple[str, Mapping[str, Any]]]:
    """``(row name, summary)`` of each pose method the summary holds (its ``methods``),
    or of the one pose it reports."""
    methods = summary.get("methods") or {}
    if not methods:
        return [(method, summary)]
    rows = []
    for k, s in methods.items():
        name = f"{method} {METHOD_NAMES.get(k, k)}"
        if "n_found" in s:  # keypoints + PnP over the images where it found a pose
            name += f" ({s['n_found']} of {s['n_images']} images)"
        rows.append((name, s))
    return rows


def format_table2(
    summary: Mapping[str, Any],
    *,
    method: str = "satpose",
    compare: Mapping[str, Mapping[str, float | None]] | None = None,
) -> str:
    """Plain-text table laid out like the paper's Table II, then the scores.

    ``compare`` adds rows above ours (e.g. :data:`PAPER_TABLE2`); missing values
    print as ``-``. A summary with several pose methods gets one row each (same
    images, same boxes) and a line each with its scores and share of flips.
    """
    ours = method_entries(summary, method)
    cells = table2_rows([*(compare or {}).items(), *((n, s["table2"]) for n, s in ours)])
    headers = TABLE2_HEADER
    widths = [max(len(r[i]) for r in [headers, *cells]) for i in range(len(headers))]

    def line(r: Sequence[str]) -> str:
        return "  ".join(
            r[i].ljust(widths[i]) if i == 0 else r[i].rjust(widths[i]) for i in range(len(r))
        )

    out = [line(headers), "  ".join("-" * w for w in widths), *(line(r) for r in cells)]

    def num(key: str) -> str:
        return format_number(summary.get(key), SCORE_DECIMALS)

    where = " ".join(x for x in (summary.get("dataset", ""), summary.get("split", "")) if x)
    out.append("")
    out.append(
        f"{method}: n = {summary['n']}{f' ({where})' if where else ''}, "
        f"SPEED score {num('speed_score')}, SPEED+ score {num('speedplus_score')}, "
        f"relative e_T mean {num('mean_t_rel')} / median {num('median_t_rel')}"
    )
    if len(ours) > 1:
        for name, s in ours:
            flips = format_number(s.get("share_rot_over_90"), 3)
            out.append(
                f"  {name}: SPEED score {format_number(s.get('speed_score'), SCORE_DECIMALS)}, "
                f"median relative e_T {format_number(s.get('median_t_rel'), SCORE_DECIMALS)}, "
                f"share of rotation errors over 90 deg {flips}"
            )
        counts = summary.get("method_counts") or {}
        if counts:
            used = ", ".join(f"{k} {v}" for k, v in counts.items())
            out.append(f"  reported pose by method: {used}")
    pb = summary.get("pose_box")
    if pb:
        # the keypoints projected under the PnP pose (the detector's box elsewhere);
        # the IoU columns above are the detector's
        out.append(
            f"  box of the pose ({pb['n_pose']} images with a PnP pose, the detector's box "
            f"elsewhere): mean IoU {format_number(pb['mean_iou'], 4)}, median "
            f"{format_number(pb['median_iou'], 4)}, under 0.5 "
            f"{format_number(pb['share_iou_under_half'], 3)}"
        )
    return "\n".join(out)


def table2_text(summary: Mapping[str, Any]) -> str:
    """A summary's Table II and scores as an aligned list (for the terminal)."""
    t2 = summary.get("table2", {})
    items = [(c.label, format_number(t2.get(c.key), c.decimals)) for c in TABLE2_COLUMNS]
    items += [
        ("SPEED score", format_number(summary.get("speed_score"), SCORE_DECIMALS)),
        ("SPEED+ score", format_number(summary.get("speedplus_score"), SCORE_DECIMALS)),
    ]
    return "\n".join(f"  {name:<30} {value:>10}" for name, value in items)


#: Columns of :func:`format_groups`: (header, summary -> value, decimals).
GROUP_COLUMNS: tuple[tuple[str, Callable[[Mapping[str, Any]], Any], int], ...] = (
    ("n", lambda s: s.get("n"), 0),
    ("Mean IoU", lambda s: s["table2"].get("mean_iou"), 4),
    ("Median IoU", lambda s: s["table2"].get("median_iou"), 4),
    ("IoU < 0.5", lambda s: s.get("share_iou_under_half"), 3),
    ("Median e_R (deg)", lambda s: s["table2"].get("median_rot_deg"), 4),
    ("Median e_T (m)", lambda s: s["table2"].get("median_t_m"), 4),
)


def group_rows(summary: Mapping[str, Any]) -> list[tuple[str, ...]]:
    """One row of cells (under ``("Images", *GROUP_COLUMNS headers)``) per group of
    a summary's ``by_background`` and ``by_size`` (:func:`satpose.metrics.summarize_groups`)."""
    rows = []
    for key, what in (("by_background", "background"), ("by_size", "size")):
        for name, sub in (summary.get(key) or {}).items():
            cells = (format_number(get(sub), d) for _, get, d in GROUP_COLUMNS)
            rows.append((f"{what} {name}", *cells))
    return rows


def format_groups(summary: Mapping[str, Any]) -> str:
    """Plain-text table of :func:`group_rows` ("" when the summary has no groups)."""
    rows = group_rows(summary)
    if not rows:
        return ""
    headers = ("Images", *(h for h, _, _ in GROUP_COLUMNS))
    widths = [max(len(r[i]) for r in [headers, *rows]) for i in range(len(headers))]
    return "\n".join(
        "  ".join(c.ljust(widths[i]) if i == 0 else c.rjust(widths[i]) for i, c in enumerate(r))
        for r in [headers, tuple("-" * w for w in widths), *rows]
    )
