"""The score registry: each score is one module that registers what it needs from a trial, the block
it writes into scores.json and the summary metrics it fills (their records: evaluation.metrics).

A score is ``Score(name, key, metrics, needs, compute)``; ``compute(scorer, trial)`` gets the
TrialScorer (its settings and shared models, loaded once) and the TrialView below, and returns a
ScoreOutput. ``TrialScorer.score`` runs every registered score in order. Adding a score: register its
metric records, then ``SCORES.register(Score(...))`` in its module, imported by evaluation.scores; a
score with settings of its own gives ``options=`` a dataclass, and ScoreConfig gains its section
(``options.<name>``) with no other change.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from pipeline.common.registry import Catalog

if TYPE_CHECKING:
    from pipeline.trial import TrialReader

    from .clay import ClayState

NEEDS = ("images", "clay", "clusters", "goal")  # what of a trial a score may read


class Frame:
    """One scored state of a trial: a step index or 'final', its image, and its clay (loaded once)."""

    def __init__(self, step: int | str, image: Path | None, load_clay: Callable[[], "ClayState | None"]):
        self.step, self.image, self._load, self._clay, self._loaded = step, image, load_clay, None, False

    def clay(self) -> "ClayState | None":
        if not self._loaded:
            self._clay, self._loaded = self._load(), True
        return self._clay


@dataclass
class TrialView:
    """What the scores read of one trial: its reader, its frames (steps, then 'final') and its shape."""

    reader: "TrialReader"
    frames: list[Frame]

    @property
    def shape(self) -> str:
        return self.reader.shape

    @property
    def final(self) -> Frame | None:
        return next((f for f in self.frames if f.step == "final"), None)


@dataclass
class ScoreOutput:
    """A score's part of scores.json: its block, its summary values, and any further top-level keys."""

    block: dict | None
    summary: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Score:
    name: str  # registry name
    key: str  # the scores.json key of its block
    metrics: tuple[str, ...]  # the summary metrics it fills
    needs: tuple[str, ...]  # of NEEDS
    compute: Callable  # (scorer, view: TrialView) -> ScoreOutput
    timing: str | None = None  # the key of its seconds in scores.json's timings
    # its own settings: a dataclass (an optional ``check()`` raises InputError), set as ScoreConfig.options[name]
    # (`sculpt score --set options.<name>.<field>=VALUE`) and read with ``scorer.options(name)``
    options: type | None = None

    def __post_init__(self):
        bad = [n for n in self.needs if n not in NEEDS]
        if bad:
            raise ValueError(f"score {self.name!r}: unknown needs {bad}; valid: {NEEDS}")


class ScoreRegistry(Catalog[Score]):
    """Scores by name, in registration order (the order they run and their blocks appear)."""

    def register(self, score: Score) -> Score:
        from .metrics import METRICS

        for m in score.metrics:
            METRICS.get(m)  # a score fills only metrics that have a record
        return super().register(score)


SCORES = ScoreRegistry("score")
