"""`sculpt report` end to end on synthetic scores.json files (per the schema) and synthetic ratings."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from pipeline.cli.main import main
from report_inputs import SHAPES, TEMPLATES, make_inputs


def test_report_end_to_end(tmp_path, capsys):
    trials, ratings, known = make_inputs(tmp_path)
    out = tmp_path / "reports" / "synthetic"
    rc = main(["report", "--ratings", str(ratings), "--scores", *trials, "--out", str(out),
               "--title", "Synthetic test report", "--bootstrap", "200", "--seed", "3"])
    assert rc == 0
    for name in ("table2.csv", "table2.md", "table2.tex", "welch.json", "welch.md", "alpha.json", "scores.csv",
                 "fits.csv", "report.md", "report.html", "config.json", "figures/ratings.png",
                 "figures/fits_clip.png", "figures/fits_pointclip.png"):
        assert (out / name).is_file(), name
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temporary folder left

    t2 = pd.read_csv(out / "table2.csv")
    row = t2[t2["shape"] == "line"].iloc[0]
    clip = known["clip"][("line", "oracle")]
    assert row["oracle_clip_mean"] == pytest.approx(np.mean(clip))
    assert row["oracle_clip_std"] == pytest.approx(np.std(clip))  # population std
    prompt = known["prompt"][("line", "pipeline")]
    assert row["pipeline_prompt_mean"] == pytest.approx(np.mean(prompt))
    assert row["pipeline_prompt_n"] == len(prompt)
    assert row["pipeline_llm_mean"] == 2 and row["oracle_llm_mean"] == 3

    welch = json.loads((out / "welch.json").read_text())
    assert set(welch) == {"CLIP", "LLM", "H. Prompt", "H. Quality"}
    a = [v for (s, src), vs in known["clip"].items() if src == "pipeline" for v in vs]
    b = [v for (s, src), vs in known["clip"].items() if src == "oracle" for v in vs]
    ref = stats.ttest_ind(a, b, equal_var=False)
    assert welch["CLIP"]["pooled"]["t"] == pytest.approx(ref.statistic)
    assert set(welch["CLIP"]["by_level"]) == set(SHAPES)
    assert welch["LLM"]["pooled"]["note"]  # constant LLM ratings in each group: t undefined, said so

    alpha = json.loads((out / "alpha.json").read_text())
    assert set(alpha) == {"prompt", "quality"} and alpha["prompt"]["n_raters"] == 6
    assert alpha["prompt"]["n_units"] == 12
    b = alpha["prompt"]["bootstrap"]
    assert b["low"] <= alpha["prompt"]["alpha"] <= b["high"]

    fits = pd.read_csv(out / "fits.csv")
    line = fits[(fits.metric == "clip") & (fits.source == "oracle") & (fits["shape"] == "X")
                & (fits.template == TEMPLATES[0])].iloc[0]
    assert line["slope"] == pytest.approx(0.002, abs=3e-4) and line["n"] == 12  # 2 trials x 6 numbered steps

    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "<script" not in html
    assert not re.search(r"(src|href)=\"(https?:)?//", html)
    md = (out / "report.md").read_text()
    assert "Synthetic test report" in md and "figures/ratings.png" in md and "Hayes & Krippendorff" in md
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["config"]["bootstrap"] == 200 and cfg["config"]["seed"] == 3
    assert len(cfg["inputs"]["scores"]) == len(trials) and cfg["inputs"]["ratings"]["sha256"]
    assert "numpy" in cfg["versions"]

    # the same command again refuses to overwrite, --force replaces
    assert main(["report", "--ratings", str(ratings), "--out", str(out), "--bootstrap", "0"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert (out / "fits.csv").exists()
    assert main(["report", "--ratings", str(ratings), "--out", str(out), "--bootstrap", "0", "--force"]) == 0
    assert not (out / "fits.csv").exists()


def test_report_scores_only_and_ratings_only(tmp_path):
    trials, ratings, _ = make_inputs(tmp_path, n_raters=3)
    out = tmp_path / "scores-only"
    assert main(["report", "--scores", *trials, "--out", str(out), "--no-figures"]) == 0
    md = (out / "report.md").read_text()
    assert "No ratings were given" in md
    assert not (out / "alpha.json").exists() and not list((out / "figures").iterdir())
    assert set(json.loads((out / "welch.json").read_text())) == {"CLIP", "LLM"}
    assert (out / "fits.csv").exists() and "Figures were not drawn" in md
    t2 = pd.read_csv(out / "table2.csv")
    assert t2["pipeline_prompt_mean"].isna().all() and t2["pipeline_clip_mean"].notna().all()

    out = tmp_path / "ratings-only"
    assert main(["report", "--ratings", str(ratings), "--out", str(out), "--bootstrap", "50"]) == 0
    assert (out / "figures" / "ratings.png").exists()
    md = (out / "report.md").read_text()
    assert "No scores were given" in md
    assert (out / "alpha.json").exists() and not (out / "fits.csv").exists()
    assert set(json.loads((out / "welch.json").read_text())) == {"H. Prompt", "H. Quality"}


def test_report_with_items_mapping(tmp_path):
    trials, ratings, _ = make_inputs(tmp_path, n_raters=3)
    df = pd.read_csv(ratings)
    df[["item_id", "shape", "source"]].drop_duplicates().to_csv(tmp_path / "items.csv", index=False)
    df.drop(columns=["shape", "source"]).to_csv(tmp_path / "bare.csv", index=False)
    out = tmp_path / "mapped"
    assert main(["report", "--ratings", str(tmp_path / "bare.csv"), "--items", str(tmp_path / "items.csv"),
                 "--out", str(out), "--bootstrap", "0", "--title", "<script>x</script> & co"]) == 0
    assert "H. Prompt" in json.loads((out / "welch.json").read_text())
    html = (out / "report.html").read_text()
    assert "<script" not in html and "&lt;script&gt;x&lt;/script&gt; &amp; co" in html  # escaped
    out = tmp_path / "unmapped"
    assert main(["report", "--ratings", str(tmp_path / "bare.csv"), "--out", str(out), "--bootstrap", "0"]) == 0
    assert "no shape and source" in (out / "report.md").read_text()
    assert (out / "alpha.json").exists() and not (out / "welch.json").exists()


def test_scores_table_cli(tmp_path):
    trials, _, known = make_inputs(tmp_path, n_raters=1)
    out = tmp_path / "tables" / "scores.csv"
    assert main(["stats", "scores-table", *trials[:3], str(Path(trials[3]) / "scores.json"), "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert list(df.columns) == ["trial", "shape", "source", "seed", "clip", "pointclip", "llm", "cd", "emd", "hd",
                                "iou"]
    assert len(df) == 4 and df["pointclip"].isna().all()
    assert df.loc[0, "clip"] == pytest.approx(known["clip"][("X", "pipeline")][0])
    assert json.loads((tmp_path / "tables" / "scores.config.json").read_text())["rows"] == 4


def test_human_trials_are_a_third_column_group_and_compared_by_default(tmp_path):
    from report_inputs import scores_json

    trials, ratings, _ = make_inputs(tmp_path)
    for si, shape in enumerate(SHAPES):
        for k in range(2):
            d = tmp_path / "trials" / f"human-{shape}-{k}"
            d.mkdir(parents=True)
            (d / "scores.json").write_text(json.dumps(scores_json(d.name, shape, "human", 50 + si * 2 + k,
                                                                  0.32 + 0.01 * k, 4 + k % 2)))
            trials.append(str(d))
    out = tmp_path / "report"
    assert main(["report", "--ratings", str(ratings), "--scores", *trials, "--out", str(out), "--bootstrap", "0",
                 "--no-figures"]) == 0
    header = (out / "table2.md").read_text().splitlines()[0]
    assert header.index("Full pipeline: CLIP") < header.index("Oracle (simulated): CLIP") < header.index(
        "Human oracle: CLIP")
    welch = json.loads((out / "welch.json").read_text())
    assert {"CLIP: pipeline − oracle", "CLIP: pipeline − human", "H. Prompt: pipeline − oracle"} <= set(welch)
    assert welch["CLIP: pipeline − human"]["pooled"]["b"] == "human"
    # the ratings have no human items: that comparison is named as not computed
    assert "Welch test of H. Prompt (pipeline − human) not computed" in (out / "report.md").read_text()
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["sources"] == ["pipeline", "oracle", "human"]
    assert "--sources pipeline,oracle,human" in config["command"]


def test_a_score_no_trial_has_gets_no_welch_rows_only_its_reason(tmp_path):
    trials, ratings, _ = make_inputs(tmp_path)
    for t in trials:
        path = Path(t) / "scores.json"
        s = json.loads(path.read_text())
        s["summary"]["clip"] = None
        s["clip"] = {"available": False, "reason": "CLIP weights are not in the cache", "steps": []}
        path.write_text(json.dumps(s))
    out = tmp_path / "report"
    assert main(["report", "--ratings", str(ratings), "--scores", *trials, "--out", str(out), "--bootstrap", "0",
                 "--no-figures"]) == 0
    welch = json.loads((out / "welch.json").read_text())
    assert "CLIP" not in welch and {"LLM", "H. Prompt"} <= set(welch)
    md = (out / "report.md").read_text()
    assert "CLIP: not computed for" in md and "CLIP weights are not in the cache" in md
    assert "each group needs at least 2 values" not in md
