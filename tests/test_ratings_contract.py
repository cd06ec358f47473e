"""The ratings contract (pipeline.trial.ratings) is the one the survey writes and analysis reads."""

from __future__ import annotations

from analysis import alpha, ratings, table2
from pipeline.trial import ratings as contract
from survey_app import storage


def test_survey_and_analysis_share_the_questions_scale_and_columns():
    assert storage.QUESTIONS == ratings.QUESTIONS == contract.QUESTIONS == ("prompt", "quality")
    assert (storage.RATING_MIN, storage.RATING_MAX) == (1, 5) and alpha.DOMAIN == ratings.SCALE == (1, 2, 3, 4, 5)
    assert storage.RATING_COLUMNS[:4] == ratings.REQUIRED == ("rater_id", "item_id", "question", "rating")
    assert [k for k, _ in table2.QUESTION_COLUMNS] == list(contract.QUESTIONS)


def test_sources_are_labelled_as_design_says():
    assert contract.source_label("pipeline") == "Full pipeline"
    assert contract.source_label("oracle") == "Oracle (simulated)"  # never passed off as a person
    assert contract.source_label("human") == "Human oracle"
    assert contract.source_label("robot-7") == "robot-7"
    assert contract.source_label("oracle", {"oracle": "Search"}) == "Search"
    assert table2.source_label(table2.Table2Config(), "oracle") == "Oracle (simulated)"
