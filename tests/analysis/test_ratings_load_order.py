"""load_ratings checks every row at once: the error names the first bad row from the top (within a row:
rater_id, item_id, question, rating), as a row-by-row reading would, and big tables load the same."""

from __future__ import annotations

import pytest

from analysis.ratings import load_ratings
from bench.bench_analysis import write_ratings
from pipeline.common.errors import InputError

HEADER = "rater_id,item_id,question,rating,shape,source\n"


def table(tmp_path, rows: list[str]):
    path = tmp_path / "r.csv"
    path.write_text(HEADER + "".join(r + "\n" for r in rows))
    return path


@pytest.mark.parametrize("rows, message", [
    (["a,i1,prompt,3,X,pipeline", "a,i2,nope,3,X,pipeline", "a,i3,prompt,9,X,pipeline"],
     r"row 2, column 'question': unknown question 'nope'"),
    (["a,i1,prompt,3,X,pipeline", "a,i2,prompt,9,X,pipeline", "a,i3,nope,3,X,pipeline"],
     r"row 2, column 'rating': 9 is outside 1..5"),
    (["a,i1,prompt,3,X,pipeline", ",i2,nope,x,X,pipeline"], r"row 2, column 'rater_id': blank rater_id"),
    (["a,i1,prompt,3,X,pipeline", "a,,prompt,x,X,pipeline"], r"row 2, column 'item_id': blank item_id"),
    (["a,i1,prompt, 3.0 ,X,pipeline", "a,i2,prompt,３,X,pipeline"],
     r"row 2, column 'rating': '３' is not an integer rating 1..5"),
    (["a,i1,prompt,3,X,pipeline", "b,i1,prompt,3,line,pipeline"],
     r"row 2, column 'shape': item 'i1' has shape 'line' here and 'X' on an earlier row"),
])
def test_first_bad_row_is_named(tmp_path, rows, message):
    with pytest.raises(InputError, match=message):
        load_ratings(table(tmp_path, rows))


def test_valid_values_are_read_as_integers(tmp_path):
    df = load_ratings(table(tmp_path, ["a,i1,prompt,3.0,X,pipeline", "a,i1,quality,+5,X,pipeline"]))
    assert df["rating"].tolist() == [3, 5] and str(df["rating"].dtype) == "int64"


def test_a_generated_large_table_loads_whole(tmp_path):
    path = write_ratings(tmp_path / "big.csv", 20_000, seed=4)
    df = load_ratings(path)
    assert len(df) == 20_000 and set(df["rating"]) == {1, 2, 3, 4, 5}
    assert df.groupby(["rater_id", "item_id"]).size().eq(2).all()
