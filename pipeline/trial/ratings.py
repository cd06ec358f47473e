"""The ratings table (DESIGN.md, 'The ratings table'): the contract the survey writes and analysis
reads, written once here.

One row per answer: REQUIRED columns, then what survey exports add (EXPORT_COLUMNS). ``question`` is
one of QUESTIONS, ``rating`` an integer on SCALE. ``source`` is a trial source; SOURCE_LABELS are how
the sources are shown to readers of a table or a figure (another label is shown as it is).
"""

from __future__ import annotations

QUESTIONS = ("prompt", "quality")
QUESTION_TEXT = {  # as raters read them (survey_app)
    "prompt": "How well does this shape match the prompt '{shape}'?",
    "quality": "What would you rate the quality of this shape?",
}
QUESTION_LABELS = {"prompt": "H. Prompt", "quality": "H. Quality"}  # column titles (the paper's Table 2)
QUESTION_TITLES = {"prompt": "H. Prompt: how well does the shape match the prompt?",
                   "quality": "H. Quality: the quality of the shape"}
SCALE = (1, 2, 3, 4, 5)
RATING_MIN, RATING_MAX = SCALE[0], SCALE[-1]
SCALE_ENDS = {"prompt": ("not at all", "extremely"), "quality": ("poor", "excellent")}

REQUIRED = ("rater_id", "item_id", "question", "rating")
OPTIONAL = ("shape", "source", "trial", "position", "shown_at", "answered_at")
EXPORT_COLUMNS = REQUIRED + OPTIONAL + ("attention_check", "attention_expected", "rater_attention_passed")
ITEM_COLUMNS = ("item_id", "shape", "source")
ATTENTION_SOURCE = "attention-check"  # the source of the survey's attention-check items

SOURCE_LABELS = {
    "pipeline": "Full pipeline",
    "oracle": "Oracle (simulated)",  # the oracle sculptor in the clay world, not a person
    "human": "Human oracle",  # recorded captures of a person sculpting: the paper's oracle
}


PAPER_SHAPES = ("X", "line", "flower", "column", "pyramid", "airplane", "chair", "pottery")  # its Table 2's rows


def shape_order(shapes) -> list[str]:
    """``shapes`` with the paper's eight first, in its order, then the others as first seen."""
    seen = list(dict.fromkeys(shapes))
    return [s for s in PAPER_SHAPES if s in seen] + [s for s in seen if s not in PAPER_SHAPES]


def source_order(sources) -> list[str]:
    """``sources`` in the one order every table and test uses: pipeline, oracle, human, then the others
    alphabetically (so a difference is always pipeline - oracle, as the report states it)."""
    known = list(SOURCE_LABELS)
    return sorted(dict.fromkeys(sources), key=lambda s: (known.index(s) if s in known else len(known), s))


def source_label(source: str, labels: dict[str, str] | None = None) -> str:
    """How ``source`` is shown: the caller's label, else SOURCE_LABELS, else the source itself."""
    return (labels or {}).get(source) or SOURCE_LABELS.get(source) or source
