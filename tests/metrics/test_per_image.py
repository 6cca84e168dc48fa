"""The per-image table (rows, CSV, column view), its summary, grouped summaries and
Table II, against hand-computed values."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from satpose.errors import SatposeError
from satpose.geometry import quat_from_axis_angle, random_quaternions
from satpose.metrics import (
    PAPER_TABLE2,
    PER_IMAGE_COLUMNS,
    PIPELINE_COLUMNS,
    TABLE2_HEADER,
    PerImage,
    format_number,
    format_table2,
    per_image_table,
    read_per_image_csv,
    speed_score,
    summarize,
    summarize_by,
    table2_rows,
    table2_text,
    write_per_image_csv,
)

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _example():
    """Three images: 90 deg and 5 m off; exact; 0.1 deg (sign-flipped q) and 0.3 m off."""
    filenames = ["img000001.jpg", "img000002.jpg", "img000003.jpg"]
    axes = np.array([[0.0, 0, 1], [1, 0, 0], [1, 0, 0]])
    z90, x40, x401 = quat_from_axis_angle(axes, np.radians([90.0, 40.0, 40.1]))
    q_gt = np.array([IDENTITY, IDENTITY, x40])
    q_est = np.array([z90, IDENTITY, -x401])
    r_gt = np.array([[0.0, 0.0, 10.0], [0.0, 0.0, 20.0], [1.0, 2.0, 2.0]])
    r_est = r_gt + [[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.3]]
    box_gt = np.array([[0, 0, 10, 10], [0, 0, 10, 10], [0, 0, 10, 10]], dtype=float)
    box_est = np.array([[5, 0, 15, 10], [0, 0, 10, 10], [2, 2, 4, 4]], dtype=float)
    return filenames, q_est, r_est, q_gt, r_gt, box_est, box_gt


def test_per_image_table_columns_and_values():
    rows = per_image_table(*_example())
    assert [list(r) for r in rows] == [list(PER_IMAGE_COLUMNS)] * 3
    r0, r1, r2 = rows
    assert r0["filename"] == "img000001.jpg"
    assert r0["e_rot_deg"] == pytest.approx(90.0)
    assert (r0["e_t_m"], r0["e_t_rel"], r0["distance_m"]) == (5.0, 0.5, 10.0)
    assert r0["iou"] == pytest.approx(1 / 3)
    assert r0["score_speed"] == pytest.approx(math.pi / 2 + 0.5)
    assert (r1["e_rot_deg"], r1["score_speed"], r1["iou"]) == (0.0, 0.0, 1.0)
    assert r2["e_rot_deg"] == pytest.approx(0.1)  # sign of q does not matter
    assert r2["e_t_rel"] == pytest.approx(0.1)  # 0.3 m at 3 m
    assert r2["score_speedplus"] == pytest.approx(0.1)  # rotation below 0.169 deg
    assert r2["score_speed"] == pytest.approx(math.radians(0.1) + 0.1)
    assert (r2["qw_est"], r2["rz_est"]) == pytest.approx((-math.cos(math.radians(20.05)), 2.3))
    assert [r0[f"box_est_{c}"] for c in ("x0", "y0", "x1", "y1")] == [5, 0, 15, 10]


def test_share_of_flips_counts_attitudes_over_90_deg():
    f, q_est, r_est, q_gt, r_gt, b_est, b_gt = _example()
    half_turn = np.array([0.0, 0.0, 0.0, 1.0])  # 180 deg about z from the identity
    q_flip = np.array([half_turn, q_gt[1], q_est[2]])
    s = summarize(per_image_table(f, q_flip, r_est, q_gt, r_gt, b_est, b_gt))
    assert s["share_rot_over_90"] == pytest.approx(1 / 3)


def test_per_image_table_without_boxes():
    f, q_est, r_est, q_gt, r_gt, _, _ = _example()
    rows = per_image_table(f, q_est, r_est, q_gt, r_gt)
    assert all(math.isnan(r["iou"]) and math.isnan(r["box_gt_x0"]) for r in rows)
    s = summarize(rows)
    assert s["table2"]["mean_iou"] is None and s["table2"]["median_iou"] is None
    assert s["table2"]["mean_rot_deg"] == pytest.approx((90.0 + 0.0 + 0.1) / 3)
    json.dumps(s, allow_nan=False)  # metrics.json stays strict JSON


def test_summarize_hand_computed():
    rows = per_image_table(*_example())
    s = summarize(rows, split="synthetic/validation", dataset="speedplus")
    assert set(s) == {
        "n",
        "table2",
        "speed_score",
        "speedplus_score",
        "mean_t_rel",
        "median_t_rel",
        "share_rot_over_90",
        "share_iou_under_half",
        "split",
        "dataset",
    }
    assert s["share_rot_over_90"] == 0.0  # 90 deg exactly is no flip
    assert s["share_iou_under_half"] == pytest.approx(2 / 3)  # IoU 1/3 and 0.04
    assert s["n"] == 3 and s["split"] == "synthetic/validation" and s["dataset"] == "speedplus"
    t2 = s["table2"]
    assert t2["mean_iou"] == pytest.approx((1 / 3 + 1 + 0.04) / 3)
    assert t2["median_iou"] == pytest.approx(1 / 3)
    assert t2["mean_rot_deg"] == pytest.approx((90 + 0 + 0.1) / 3)
    assert t2["median_rot_deg"] == pytest.approx(0.1)
    assert t2["mean_t_m"] == pytest.approx((5 + 0 + 0.3) / 3)
    assert t2["median_t_m"] == pytest.approx(0.3)
    assert s["mean_t_rel"] == pytest.approx(0.2) and s["median_t_rel"] == pytest.approx(0.1)
    assert s["speed_score"] == pytest.approx((math.pi / 2 + 0.5 + math.radians(0.1) + 0.1) / 3)
    assert s["speedplus_score"] == pytest.approx((math.pi / 2 + 0.5 + 0.1) / 3)
    # The same from columns.
    cols = {k: [r[k] for r in rows] for k in PER_IMAGE_COLUMNS}
    assert summarize(cols, split="synthetic/validation", dataset="speedplus") == s
    with pytest.raises(ValueError):
        summarize([])


def test_non_finite_prediction_voids_pose_statistics():
    f, q_est, r_est, q_gt, r_gt, box_est, box_gt = _example()
    q_est = q_est.copy()
    q_est[1] = np.nan  # a diverged network
    box_est = box_est.copy()
    box_est[0] = np.nan  # a missed detection
    rows = per_image_table(f, q_est, r_est, q_gt, r_gt, box_est, box_gt)
    assert math.isnan(rows[1]["e_rot_deg"]) and math.isnan(rows[1]["score_speed"])
    assert rows[0]["iou"] == 0.0
    s = summarize(rows)
    assert s["speed_score"] is None and s["speedplus_score"] is None
    assert s["table2"]["mean_rot_deg"] is None and s["table2"]["median_rot_deg"] is None
    assert s["table2"]["mean_t_m"] == pytest.approx(5.3 / 3)  # translations were fine
    assert s["table2"]["mean_iou"] == pytest.approx((0 + 1 + 0.04) / 3)
    json.dumps(s, allow_nan=False)


def test_summary_score_matches_speed_score():
    rng = np.random.default_rng(3)
    q_gt = random_quaternions(50, rng)
    q_est = q_gt + 0.002 * rng.normal(size=q_gt.shape)
    r_gt = np.column_stack([rng.normal(size=(50, 2)), rng.uniform(3, 40, 50)])
    r_est = r_gt + 0.01 * rng.normal(size=r_gt.shape)
    s = summarize(per_image_table([f"{i}.jpg" for i in range(50)], q_est, r_est, q_gt, r_gt))
    assert s["speed_score"] == pytest.approx(speed_score(q_est, r_est, q_gt, r_gt))
    assert s["speedplus_score"] == pytest.approx(
        speed_score(q_est, r_est, q_gt, r_gt, apply_thresholds=True)
    )
    assert s["speedplus_score"] < s["speed_score"]


def test_per_image_csv_round_trip(tmp_path):
    f, q_est, r_est, q_gt, r_gt, box_est, box_gt = _example()
    rows = per_image_table(f, q_est, r_est, q_gt, r_gt, box_est=box_est)  # no GT boxes
    path = tmp_path / "eval" / "val" / "per_image.csv"
    write_per_image_csv(path, rows)
    assert sorted(p.name for p in path.parent.iterdir()) == ["per_image.csv"]  # no temp left
    assert path.read_text().splitlines()[0] == ",".join(PER_IMAGE_COLUMNS)
    back = read_per_image_csv(path)
    assert len(back) == 3
    for a, b in zip(rows, back, strict=True):
        assert a["filename"] == b["filename"]
        for c in PER_IMAGE_COLUMNS[1:]:
            assert (math.isnan(a[c]) and math.isnan(b[c])) or a[c] == b[c], c  # exact
    assert summarize(back) == summarize(rows)
    assert not any(c in b for b in back for c in PIPELINE_COLUMNS)  # none written


def test_pipeline_columns_follow_where_rows_have_them(tmp_path):
    rows = per_image_table(*_example()[:5])
    rows[0].update(method="fused", confidence=0.75, flagged=0.0)
    rows[1].update(method="transformer", confidence=0.125, flagged=1.0)
    path = tmp_path / "per_image.csv"
    write_per_image_csv(path, rows)  # the third row has none: empty fields
    assert path.read_text().splitlines()[0].split(",")[-3:] == list(PIPELINE_COLUMNS)
    back = read_per_image_csv(path)
    assert [b["method"] for b in back] == ["fused", "transformer", ""]
    assert [b["confidence"] for b in back][:2] == [0.75, 0.125]
    assert [b["flagged"] for b in back][:2] == [0.0, 1.0]
    assert math.isnan(back[2]["confidence"]) and math.isnan(back[2]["flagged"])
    assert summarize(back) == summarize(rows)


def test_read_per_image_csv_errors(tmp_path):
    with pytest.raises(SatposeError, match="cannot read"):
        read_per_image_csv(tmp_path / "missing.csv")
    bad = tmp_path / "per_image.csv"
    bad.write_text("filename,iou\nimg.jpg,0.5\n")
    with pytest.raises(SatposeError, match="missing qw_gt") as e:
        read_per_image_csv(bad)
    assert str(bad) in str(e.value)
    write_per_image_csv(bad, per_image_table(*_example()))
    text = bad.read_text().splitlines()
    text[2] = text[2].replace(text[2].split(",")[1], "oops", 1)
    bad.write_text("\n".join(text) + "\n")
    with pytest.raises(SatposeError, match="line 3"):
        read_per_image_csv(bad)


def test_format_table2():
    s = summarize(per_image_table(*_example()), split="val", dataset="speed")
    text = format_table2(s, method="ours", compare=PAPER_TABLE2)
    lines = text.splitlines()
    assert lines[0].split("  ")[0].strip() == "Method"
    for header in ("Mean IoU", "Median IoU", "Mean e_R (deg)", "Median e_T (m)"):
        assert header in lines[0]
    ours = next(line for line in lines if line.startswith("ours "))
    assert ours.split()[1:] == [
        f"{(1 / 3 + 1 + 0.04) / 3:.4f}",
        "0.3333",
        f"{90.1 / 3:.4f}",
        "0.1000",
        f"{5.3 / 3:.4f}",
        "0.3000",
    ]
    urso = next(line for line in lines if line.startswith("URSONet"))
    assert urso.split()[1:3] == ["-", "-"]
    assert "0.9610" in text and "SPEED score" in text and "n = 3 (speed val)" in text
    # All table rows line up.
    assert len({len(line) for line in lines[:7]}) == 1


def test_read_per_image_csv_blank_fields_are_nan(tmp_path):
    path = tmp_path / "per_image.csv"
    write_per_image_csv(path, per_image_table(*_example()))
    text = path.read_text().splitlines()
    cells = text[1].split(",")
    cells[PER_IMAGE_COLUMNS.index("iou")] = "  "
    text[1] = ",".join(cells)
    path.write_text("\n".join(text) + "\n")
    back = read_per_image_csv(path)
    assert math.isnan(back[0]["iou"]) and back[1]["iou"] == 1.0


# --- the column view ----------------------------------------------------------------


def test_per_image_columns_from_rows_mapping_and_file(tmp_path):
    rows = per_image_table(*_example())
    t = PerImage.of(rows)
    assert len(t) == 3 and PerImage.of(t) is t
    assert t.filename == ("img000001.jpg", "img000002.jpg", "img000003.jpg")
    np.testing.assert_allclose(t["e_t_m"], [5.0, 0.0, 0.3], rtol=1e-15)
    assert t.block("r_est").shape == (3, 3) and t.block("box_gt").shape == (3, 4)
    np.testing.assert_array_equal(t.block("r_est")[0], [3.0, 4.0, 10.0])
    np.testing.assert_array_equal(t.block("q_gt")[1], IDENTITY)
    cols = PerImage.of({k: [r[k] for r in rows] for k in PER_IMAGE_COLUMNS})
    write_per_image_csv(tmp_path / "per_image.csv", rows)
    for other in (cols, PerImage.read(tmp_path / "per_image.csv")):
        assert other.filename == t.filename
        for c in PER_IMAGE_COLUMNS[1:]:
            np.testing.assert_array_equal(other[c], t[c])
    sub = t.select(np.array([False, True, True]))
    assert sub.filename == t.filename[1:] and len(sub) == 2
    assert len(PerImage.of([])) == 0
    with pytest.raises(ValueError, match="different lengths"):
        PerImage({"iou": np.zeros(2), "e_t_m": np.zeros(3)})


# --- summaries ----------------------------------------------------------------------


def test_summarize_a_column_view_and_rows_alike():
    rows = per_image_table(*_example())
    assert summarize(PerImage.of(rows), split="v") == summarize(rows, split="v")


def test_summarize_by_groups_hand_computed():
    rows = per_image_table(*_example())
    for row, group in zip(rows, (1.0, 0.0, 1.0), strict=True):
        row["domain"] = group
    groups = summarize_by(rows, "domain", split="val")
    assert list(groups) == [1.0, 0.0]  # order of first appearance
    one, zero = groups[1.0], groups[0.0]
    assert one["n"] == 2 and zero["n"] == 1 and one["split"] == "val"
    assert one["table2"]["mean_rot_deg"] == pytest.approx((90 + 0.1) / 2)
    assert one["table2"]["median_t_m"] == pytest.approx((5 + 0.3) / 2)
    assert zero["table2"]["mean_iou"] == 1.0 and zero["speed_score"] == 0.0
    rows[1]["domain"] = math.nan  # no group
    assert list(summarize_by(rows, "domain")) == [1.0]
    by_name = summarize_by(rows, "filename")
    assert list(by_name) == [r["filename"] for r in rows]
    assert by_name["img000001.jpg"]["table2"]["mean_t_m"] == 5.0


def test_summarize_by_keeps_a_diverged_group_empty():
    f, q_est, r_est, q_gt, r_gt, box_est, box_gt = _example()
    q_est = q_est.copy()
    q_est[2] = np.nan
    rows = per_image_table(f, q_est, r_est, q_gt, r_gt, box_est, box_gt)
    groups = summarize_by({**PerImage.of(rows).columns, "g": [0, 0, 1]}, "g")
    assert groups[0.0]["table2"]["mean_rot_deg"] == pytest.approx(45.0)
    assert groups[1.0]["table2"]["mean_rot_deg"] is None
    assert groups[1.0]["speed_score"] is None


# --- Table II -----------------------------------------------------------------------


def test_paper_rows_are_the_papers_table2():
    # Table II of the paper: Mean / Median IoU, e_R (deg), e_T (m); URSONet gives no IoU.
    printed = {
        "SPN": (0.8582, 0.8908, 8.4254, 7.0689, 0.2937, 0.1803),
        "HRNet+PE": (0.9534, 0.9634, 0.7277, 0.5214, 0.0359, 0.0147),
        "URSONet": (None, None, 3.1036, 2.6205, 2.1890, 1.2718),
        "Proposed (paper)": (0.9610, 0.9727, 0.6812, 0.5027, 0.0320, 0.0144),
    }
    keys = ("mean_iou", "median_iou", "mean_rot_deg", "median_rot_deg", "mean_t_m", "median_t_m")
    assert {m: tuple(v[k] for k in keys) for m, v in PAPER_TABLE2.items()} == printed


def test_table2_rows_and_terminal_text():
    s = summarize(per_image_table(*_example()))
    s["table2"]["median_iou"] = math.nan
    rows = table2_rows([("ours", s["table2"]), ("URSONet", PAPER_TABLE2["URSONet"])])
    assert len(TABLE2_HEADER) == 7 and TABLE2_HEADER[0] == "Method"
    assert rows[0] == ("ours", f"{(1 / 3 + 1.04) / 3:.4f}", "-", f"{90.1 / 3:.4f}", "0.1000",
                       f"{5.3 / 3:.4f}", "0.3000")  # fmt: skip
    assert rows[1][:4] == ("URSONet", "-", "-", "3.1036")
    lines = table2_text(s).splitlines()
    assert [line.split()[-1] for line in lines] == [
        f"{(1 / 3 + 1.04) / 3:.4f}", "-", f"{90.1 / 3:.4f}", "0.1000", f"{5.3 / 3:.4f}", "0.3000",
        f"{s['speed_score']:.5f}", f"{s['speedplus_score']:.5f}",
    ]  # fmt: skip
    assert lines[2].split()[:3] == ["mean", "rotation", "error"]
    assert (format_number(None), format_number(math.inf), format_number(0.12345, 3)) == (
        "-",
        "-",
        "0.123",
    )


def test_table2_has_one_row_per_pose_method():
    from satpose.metrics import PAPER_TABLE2, format_table2

    rows = per_image_table(*_example())
    s = summarize(rows)
    one = format_table2(s, compare=PAPER_TABLE2)
    assert one.count("satpose") == 2  # its row and its scores line
    f, q_est, r_est, q_gt, r_gt, b_est, b_gt = _example()
    exact = summarize(per_image_table(f, q_gt, r_gt, q_gt, r_gt, b_est, b_gt))
    s["methods"] = {"transformer": summarize(rows), "fused": exact}
    s["method_counts"] = {"fused": 2, "transformer": 1}
    text = format_table2(s, compare=PAPER_TABLE2)
    lines = text.splitlines()
    dual = next(x for x in lines if x.startswith("satpose dual transformer"))
    fused = next(x for x in lines if x.startswith("satpose fused"))
    assert "30.0333" in dual and "0.0000" in fused  # mean rotation errors of each method
    assert "reported pose by method: fused 2, transformer 1" in text
