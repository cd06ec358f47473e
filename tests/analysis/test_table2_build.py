"""Table 2 on a small synthetic set with known means and population stds, and its three formats."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis import table2
from pipeline.cli.main import main


@pytest.fixture
def data():
    scores = pd.DataFrame({
        "trial": ["p1", "p2", "p3", "o1", "o2", "p4", "p5"],
        "shape": ["X", "X", "X", "X", "X", "line", "line"],
        "source": ["pipeline"] * 3 + ["oracle"] * 2 + ["pipeline"] * 2,
        "clip": [0.27, 0.28, 0.29, 0.30, 0.31, 0.25, np.nan],
        "llm": [2, 2, 3, 3, 3, 4, 4],
    })
    ratings = pd.DataFrame({
        "rater_id": ["a", "b", "a", "b", "a", "b"], "item_id": ["i1", "i1", "i2", "i2", "i3", "i3"],
        "question": ["prompt", "prompt", "prompt", "prompt", "quality", "quality"],
        "rating": [4, 5, 1, 2, 3, 3], "shape": ["X", "X", "X", "X", "line", "line"],
        "source": ["oracle", "oracle", "pipeline", "pipeline", "pipeline", "pipeline"],
    })
    return scores, ratings


def test_known_means_and_population_std(data):
    scores, ratings = data
    rows = table2.build(scores, ratings)
    assert [r["shape"] for r in rows] == ["X", "line", "all shapes"]
    x = rows[0]
    assert x["pipeline"]["clip"]["mean"] == pytest.approx(0.28)
    assert x["pipeline"]["clip"]["std"] == pytest.approx(np.sqrt(2 / 3) * 0.01)  # ddof=0
    assert x["pipeline"]["llm"]["mean"] == pytest.approx(7 / 3)
    assert x["pipeline"]["llm"]["std"] == pytest.approx(0.4714, abs=1e-4)  # the paper's 2.33 +- 0.47
    assert x["oracle"]["prompt"] == {"mean": 4.5, "std": 0.5, "n": 2}
    assert x["oracle"]["quality"] == {"mean": None, "std": None, "n": 0}
    line = rows[1]
    assert line["pipeline"]["clip"] == {"mean": 0.25, "std": None, "n": 1}  # NaN dropped; one value: no spread
    assert line["pipeline"]["quality"]["mean"] == 3
    assert line["oracle"]["clip"]["n"] == 0
    allr = rows[2]
    clip = [0.27, 0.28, 0.29, 0.25]
    assert allr["pipeline"]["clip"]["mean"] == pytest.approx(np.mean(clip))
    assert allr["pipeline"]["clip"]["std"] == pytest.approx(np.std(clip))
    assert allr["pipeline"]["prompt"]["n"] == 2


def test_formats(data, tmp_path):
    scores, ratings = data
    rows = table2.build(scores, ratings)
    md = table2.to_markdown(rows)
    assert "| **X** | 0.280 ± 0.008 (n=3) | 2.33 ± 0.47 (n=3) | 1.50 ± 0.50 (n=2) | – |" in md
    assert "| **line** | 0.250 (n=1) | 4.00 ± 0.00 (n=2) |" in md  # one value: no '± 0.000'
    assert "Oracle (simulated): H. Prompt" in md and "Human" not in md  # DESIGN.md: the oracle is simulated
    tex = table2.to_latex(rows)
    assert "\\toprule" in tex and "\\bottomrule" in tex and "\\cmidrule(lr){2-5}\\cmidrule(lr){6-9}" in tex
    assert "0.280 $\\pm$ 0.008 {\\scriptsize ($n$=3)}" in tex and "\\textbf{all shapes}" in tex
    assert tex.count("\\midrule") == 2  # below the header, above 'all shapes'
    table2.to_csv(rows, tmp_path / "t.csv")
    df = pd.read_csv(tmp_path / "t.csv")
    assert df.loc[0, "pipeline_clip_mean"] == pytest.approx(0.28)
    assert np.isnan(df.loc[0, "oracle_quality_mean"]) and df.loc[0, "oracle_quality_n"] == 0


def test_sources_and_labels_are_configurable(data):
    scores, ratings = data
    cfg = table2.Table2Config(sources=("oracle", "pipeline"), labels={"oracle": "Human"})
    md = table2.to_markdown(table2.build(scores, ratings, cfg), cfg)
    header = md.splitlines()[0]
    assert header.index("Human: CLIP") < header.index("Full pipeline: CLIP")


def test_latex_escapes_shape_names():
    scores = pd.DataFrame({"shape": ["a_b & c"], "source": ["pipeline"], "clip": [0.3], "llm": [3]})
    tex = table2.to_latex(table2.build(scores, None))
    assert "\\textbf{a\\_b \\& c}" in tex


def test_table2_cli(tmp_path, capsys, data):
    _, ratings = data
    path = tmp_path / "ratings.csv"
    ratings.to_csv(path, index=False)
    assert main(["stats", "table2", "--ratings", str(path), "--format", "json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert rows[0]["oracle"]["prompt"]["mean"] == 4.5
    assert main(["stats", "table2", "--ratings", str(path), "--format", "csv"]) == 0
    assert capsys.readouterr().out.startswith("shape,pipeline_clip_mean")


def test_human_trials_join_the_table_by_default(data):
    from analysis.table2 import default_sources

    assert default_sources({"pipeline", "oracle"}) == ("pipeline", "oracle")
    assert default_sources({"pipeline", "human", "mine"}) == ("pipeline", "oracle", "human")
    scores, ratings = data
    scores = pd.concat([scores, pd.DataFrame({"trial": ["h1"], "shape": ["X"], "source": ["human"], "clip": [0.33],
                                              "llm": [5]})], ignore_index=True)
    cfg = table2.Table2Config(sources=default_sources(set(scores["source"])))
    rows = table2.build(scores, ratings, cfg)
    assert "Human oracle: CLIP" in table2.to_markdown(rows, cfg).splitlines()[0]
    assert rows[0]["human"]["clip"] == {"mean": 0.33, "std": None, "n": 1}
