"""Bad input: exit status 2, one stderr line naming file, row and column, and nothing written."""

from __future__ import annotations

import json

import pytest

from pipeline.cli.main import main

GOOD = ["rater_id,item_id,question,rating,shape,source",
        "r1,a,prompt,4,X,oracle", "r2,a,prompt,5,X,oracle", "r1,b,prompt,2,X,pipeline", "r2,b,prompt,1,X,pipeline",
        "r1,a,quality,3,X,oracle", "r2,a,quality,4,X,oracle", "r1,b,quality,2,X,pipeline",
        "r2,b,quality,2,X,pipeline"]


def table(tmp_path, lines, name="ratings.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def bad(line_no: int, line: str) -> list[str]:
    """GOOD with data row ``line_no`` (1 = first under the header) replaced."""
    out = list(GOOD)
    out[line_no] = line
    return out


CASES = {
    "missing column": ([GOOD[0].replace("rating,", "score,")] + GOOD[1:], "header row", "rating"),
    "rating 0": (bad(3, "r1,b,prompt,0,X,pipeline"), "row 3", "rating"),
    "rating 7": (bad(2, "r2,a,prompt,7,X,oracle"), "row 2", "rating"),
    "rating x": (bad(5, "r1,a,quality,x,X,oracle"), "row 5", "rating"),
    "rating 3.5": (bad(1, "r1,a,prompt,3.5,X,oracle"), "row 1", "rating"),
    "unknown question": (bad(4, "r2,b,looks,3,X,pipeline"), "row 4", "question"),
    "duplicate answer": (GOOD + ["r1,a,prompt,2,X,oracle"], "row 9", "rater_id"),
    # float() would take these; a rating is ASCII digits (each reported as typed)
    "rating fullwidth 3": (bad(2, "r2,a,prompt,\uff13,X,oracle"), "row 2", "rating"),
    "rating arabic-indic 3": (bad(2, "r2,a,prompt,\u0663,X,oracle"), "row 2", "rating"),
    "rating 1e0": (bad(3, "r1,b,prompt,1e0,X,pipeline"), "row 3", "rating"),
    "rating 1_0": (bad(3, "r1,b,prompt,1_0,X,pipeline"), "row 3", "rating"),
    "an item with two shapes": (bad(6, "r2,a,quality,4,line,oracle"), "row 6", "shape"),
    "an item with two sources": (bad(6, "r2,a,quality,4,X,pipeline"), "row 6", "source"),
}


def check_error(capsys, rc, path, row, column):
    assert rc == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert str(path) in lines[0] and row in lines[0] and f"column '{column}'" in lines[0], lines[0]


@pytest.mark.parametrize("case", list(CASES))
def test_alpha_bad_ratings(tmp_path, capsys, case):
    lines, row, column = CASES[case]
    path = table(tmp_path, lines)
    rc = main(["stats", "alpha", str(path), "--bootstrap", "10"])
    check_error(capsys, rc, path, row, column)


@pytest.mark.parametrize("case", ["missing column", "rating 7", "unknown question"])
def test_report_bad_ratings_writes_nothing(tmp_path, capsys, case):
    lines, row, column = CASES[case]
    path = table(tmp_path, lines)
    out = tmp_path / "reports" / "r"
    rc = main(["report", "--ratings", str(path), "--out", str(out), "--bootstrap", "10"])
    check_error(capsys, rc, path, row, column)
    assert not (tmp_path / "reports").exists()


def test_welch_three_levels(tmp_path, capsys):
    path = table(tmp_path, GOOD + ["r3,c,prompt,3,X,human"])
    rc = main(["stats", "welch", str(path), "--value", "rating", "--between", "source", "--where", "question=prompt"])
    check_error(capsys, rc, path, "row 9", "source")  # the row of the file, not of the filtered table
    # with --levels the third level is left out
    assert main(["stats", "welch", str(path), "--value", "rating", "--between", "source",
                 "--levels", "oracle,pipeline", "--where", "question=prompt"]) == 0
    assert json.loads(capsys.readouterr().out)["results"]["pooled"]["n_a"] == 2


def test_welch_refuses_to_pool_questions(tmp_path, capsys):
    path = table(tmp_path, GOOD)
    rc = main(["stats", "welch", str(path), "--value", "rating", "--between", "source"])
    check_error(capsys, rc, path, "all rows", "question")


def test_welch_bad_value_and_columns(tmp_path, capsys):
    path = table(tmp_path, ["trial,shape,source,clip", "t1,X,oracle,0.3", "t2,X,pipeline,abc", "t3,X,oracle,0.31"],
                 name="scores.csv")
    rc = main(["stats", "welch", str(path), "--value", "clip", "--between", "source"])
    check_error(capsys, rc, path, "row 2", "clip")
    rc = main(["stats", "welch", str(path), "--value", "cd", "--between", "source"])
    check_error(capsys, rc, path, "header row", "cd")
    rc = main(["stats", "welch", str(path), "--value", "clip", "--between", "group"])
    check_error(capsys, rc, path, "header row", "group")


def test_items_mapping_errors(tmp_path, capsys):
    bare = table(tmp_path, [line.rsplit(",", 2)[0] for line in GOOD], name="bare.csv")
    items = table(tmp_path, ["item_id,shape,source", "a,X,oracle"], name="items.csv")
    rc = main(["stats", "alpha", str(bare), "--items", str(items), "--bootstrap", "0"])
    check_error(capsys, rc, bare, "row 3", "item_id")  # item 'b' is not mapped
    items = table(tmp_path, ["item_id,shape", "a,X"], name="items2.csv")
    rc = main(["stats", "alpha", str(bare), "--items", str(items), "--bootstrap", "0"])
    check_error(capsys, rc, items, "header row", "source")


def test_bad_scores_json_writes_nothing(tmp_path, capsys):
    trial = tmp_path / "t1"
    trial.mkdir()
    (trial / "scores.json").write_text(json.dumps({"trial": "t1", "shape": "X", "source": "oracle",
                                                   "summary": {"clip": "high"}}))
    out = tmp_path / "scores.csv"
    assert main(["stats", "scores-table", str(trial), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "summary.clip" in err and "scores.json" in err
    assert not out.exists()
    assert main(["report", "--scores", str(trial), "--out", str(tmp_path / "rep")]) == 2
    assert not (tmp_path / "rep").exists()
    assert main(["report", "--scores", str(tmp_path / "nowhere"), "--out", str(tmp_path / "rep")]) == 2
    assert "no scores.json" in capsys.readouterr().err


def test_bad_settings(tmp_path, capsys):
    path = table(tmp_path, GOOD)
    assert main(["stats", "alpha", str(path), "--level", "cardinal"]) == 2
    assert "Available: nominal, ordinal, interval, ratio" in capsys.readouterr().err
    assert main(["stats", "alpha", str(path), "--method", "jackknife"]) == 2
    assert "hayes-krippendorff" in capsys.readouterr().err
    assert main(["report", "--ratings", str(path), "--out", str(tmp_path / "r"), "--sources", "a"]) == 2
    assert not (tmp_path / "r").exists()


def test_a_trailing_comma_on_every_row_is_named_not_misread(tmp_path, capsys):
    path = table(tmp_path, [GOOD[0]] + [row + "," for row in GOOD[1:]])
    assert main(["stats", "alpha", str(path), "--bootstrap", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trailing comma" in err[0] and "unknown question" not in err[0]


def test_the_ratings_as_typed_are_in_the_error(tmp_path, capsys):
    path = table(tmp_path, bad(3, "r1,b,prompt,1_0,X,pipeline"))
    assert main(["stats", "alpha", str(path), "--bootstrap", "0"]) == 2
    assert "'1_0'" in capsys.readouterr().err  # not reported as 10


def test_welch_refuses_a_nan_word_and_counts_blank_cells(tmp_path, capsys):
    rows = ["trial,shape,source,clip"] + [f"t{i},X,{'pipeline' if i % 2 else 'oracle'},0.{30 + i}" for i in range(8)]
    path = table(tmp_path, rows[:3] + ["t9,X,oracle,nan"] + rows[3:], name="scores.csv")
    assert main(["stats", "welch", str(path), "--value", "clip", "--between", "source"]) == 2
    assert "'nan'" in capsys.readouterr().err
    path = table(tmp_path, rows[:3] + ["t9,X,oracle,"] + rows[3:], name="scores.csv")
    assert main(["stats", "welch", str(path), "--value", "clip", "--between", "source"]) == 0
    assert json.loads(capsys.readouterr().out)["results"]["missing"] == 1
