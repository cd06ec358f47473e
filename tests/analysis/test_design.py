"""The survey design table in analysis: counts of an incomplete (K items per rater) design, checks that
ratings and design belong together, and the report's design line found beside a survey export."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from analysis.design import design_path_for, load_design, summarise
from pipeline.common.errors import InputError

SCULPT = [sys.executable, "-m", "pipeline.cli.main"]


def write_csv(path: Path, header: list[str], rows: list[list]) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def balanced_design(tmp_path: Path) -> tuple[Path, Path]:
    """4 raters x 3 of 6 items (each item twice), one attention card each; rater r3 left item i5 pending,
    rater r2 went idle and released i4; ratings for every answered assignment."""
    items = [f"i{k}" for k in range(6)]
    plan = {"r0": items[0:3], "r1": items[3:6], "r2": [items[0], items[1], items[4]], "r3": [items[2], items[3], items[5]]}
    design, ratings = [], []
    for rater, assigned in plan.items():
        design.append([rater, "att", 1, "attention", "answered"])
        for pos, item in enumerate(assigned, 2):
            status = "released" if (rater, item) == ("r2", "i4") else "pending" if (rater, item) == ("r3", "i5") \
                else "answered"
            design.append([rater, item, pos, "shape", status])
            if status == "answered":
                for q in ("prompt", "quality"):
                    ratings.append([rater, item, q, 3, "X", "pipeline" if int(item[1]) % 2 else "oracle"])
        for q in ("prompt", "quality"):
            ratings.append([rater, "att", q, 2, "X", "attention-check"])
    d = write_csv(tmp_path / "ratings.design.csv", ["rater_id", "item_id", "position", "kind", "status"], design)
    r = write_csv(tmp_path / "ratings.csv", ["rater_id", "item_id", "question", "rating", "shape", "source"], ratings)
    return r, d


def test_summary_of_an_incomplete_design(tmp_path):
    from analysis.ratings import load_ratings

    r, d = balanced_design(tmp_path)
    s = summarise(load_design(d), load_ratings(r), design_path=d, ratings_path=r)
    assert (s.raters, s.items, s.complete) == (4, 6, False)
    assert s.items_per_rater == (3, 3)  # the attention card is not counted
    assert s.raters_per_item == (1, 2)  # i4: r1 only once r2 released it
    assert s.answered_per_item == (1, 2)
    assert (s.released, s.pending) == (1, 1)
    assert "3 of 6 items" in s.sentence() and "missing by design" in s.sentence()


def test_complete_design_is_named_complete(tmp_path):
    rows = [[f"r{r}", f"i{i}", "answered"] for r in range(3) for i in range(4)]
    s = summarise(load_design(write_csv(tmp_path / "d.csv", ["rater_id", "item_id", "status"], rows)))
    assert s.complete and s.items_per_rater == (4, 4) and s.raters_per_item == (3, 3)
    assert s.sentence().startswith("Design: complete, each of 3 raters was assigned all 4 items")


def test_an_answer_the_design_does_not_assign_is_refused(tmp_path):
    from analysis.ratings import load_ratings

    r, d = balanced_design(tmp_path)
    df = pd.read_csv(r)
    df.loc[len(df)] = ["r0", "i5", "prompt", 4, "X", "pipeline"]
    df.to_csv(r, index=False)
    with pytest.raises(InputError, match=r"rater 'r0' answered item 'i5', which .* does not assign"):
        summarise(load_design(d), load_ratings(r), design_path=d, ratings_path=r)


@pytest.mark.parametrize("row, message", [
    (["r0", "i0", "done"], r"row 2, column 'status': 'done' is not one of answered, pending, released"),
    (["r0", "i1", "pending"], r"row 2, column 'item_id': item 'i1' is assigned twice to rater 'r0'"),
    (["", "i0", "pending"], r"row 2, column 'rater_id': blank rater_id"),
])
def test_bad_design_rows_name_file_row_and_column(tmp_path, row, message):
    d = write_csv(tmp_path / "d.csv", ["rater_id", "item_id", "status"], [["r0", "i1", "answered"], row])
    with pytest.raises(InputError, match=message):
        load_design(d)


def test_design_without_a_status_column_is_refused(tmp_path):
    d = write_csv(tmp_path / "d.csv", ["rater_id", "item_id"], [["r0", "i1"]])
    with pytest.raises(InputError, match=r"header row, column 'status': required column is missing"):
        load_design(d)


def test_design_file_is_found_beside_a_survey_export(tmp_path):
    r, d = balanced_design(tmp_path)
    assert design_path_for(r) == d
    assert design_path_for(tmp_path / "other.csv") is None


def test_report_states_the_design_found_beside_the_ratings(tmp_path):
    r, d = balanced_design(tmp_path)
    out = tmp_path / "report"
    res = subprocess.run([*SCULPT, "report", "--ratings", str(r), "--out", str(out), "--bootstrap", "0",
                          "--no-figures"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "design.json").read_text())
    assert summary["items_per_rater"] == [3, 3] and summary["design"] == str(d)
    report = (out / "report.md").read_text()
    assert "Design: incomplete, each of 4 raters was assigned 3 of 6 items" in report
    config = json.loads((out / "config.json").read_text())
    assert config["inputs"]["design"]["path"] == str(d) and "--design" in config["command"]


def test_the_unassigned_answer_is_named_by_its_row_in_the_file(tmp_path):
    from analysis.ratings import load_ratings

    r, d = balanced_design(tmp_path)
    df = pd.read_csv(r)
    first_attention = int(df.index[df["source"] == "attention-check"][0])
    df.loc[len(df)] = ["r0", "i5", "prompt", 4, "X", "pipeline"]  # after attention rows, which are dropped
    df.to_csv(r, index=False)
    assert first_attention < len(df) - 1
    with pytest.raises(InputError, match=rf"row {len(df)}: rater 'r0' answered item 'i5'"):
        summarise(load_design(d), load_ratings(r), design_path=d, ratings_path=r)
