"""The metric records: one per score that scores.json's ``summary`` carries, written once here.

A record says what a number means (label, unit, digits to print, whether higher is better, its
range) so that tables, figures and the report read it instead of keeping lists of their own.
scores.json carries the records of its metrics under ``metrics``; analysis reads them from there
and falls back to this registry for files written before the records existed.

A new score registers its record with ``register_metric`` (and a test that registers a toy one shows
the tables pick it up); the order of registration is the order of the summary columns.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from pipeline.common.errors import InputError
from pipeline.common.registry import Catalog

DIRECTIONS = ("higher", "lower")


@dataclass(frozen=True)
class Metric:
    """What one summary score is and how it is shown."""

    name: str  # key in scores.json's summary
    label: str  # column and axis title
    unit: str  # "cosine", "m", "1-5 rating", "fraction"
    digits: int  # decimals a table prints (means and stds alike)
    direction: str  # "higher" or "lower" is better
    low: float | None = None  # range of the value, where bounded
    high: float | None = None
    integer: bool = False  # one trial's value is an integer (the LLM rating)
    trajectory: bool = False  # scored at every step (a block with 'steps' in scores.json: fits, plots)
    description: str = ""

    def __post_init__(self):
        if self.direction not in DIRECTIONS:
            raise ValueError(f"metric {self.name!r}: direction must be one of {DIRECTIONS}, got {self.direction!r}")
        if self.digits < 0:
            raise ValueError(f"metric {self.name!r}: digits must be 0 or more")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, *, file: str | None = None) -> "Metric":
        """A record read back from scores.json (InputError naming the file and field when malformed)."""
        try:
            return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})
        except (TypeError, ValueError, KeyError) as e:
            raise InputError(f"not a metric record: {e}", file=file, field="metrics", value=d) from None


class MetricRegistry(Catalog[Metric]):
    """Metric records by name, in registration order."""

    def trajectory_names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self if m.trajectory)

    def records(self) -> dict[str, dict]:
        """{name: record dict} for scores.json's ``metrics``."""
        return {m.name: m.to_dict() for m in self}


METRICS = MetricRegistry("metric")
register_metric = METRICS.register

register_metric(Metric("clip", "CLIP", "cosine", 3, "higher", -1.0, 1.0, trajectory=True,
                       description="CLIP cosine similarity of the rendered view and the prompt template"))
register_metric(Metric("pointclip", "PointCLIP-v2", "cosine", 3, "higher", -1.0, 1.0, trajectory=True,
                       description="PointCLIP-v2 cosine similarity of the clay's projected depth maps and the prompt"))
register_metric(Metric("llm", "LLM", "1-5 rating", 2, "higher", 1.0, 5.0, integer=True,
                       description="the LLM's 1-5 rating of the final clusters against the prompt"))
_GOAL = ("the trial's planned goal (its goal.ply, or for older trials the smooth goal of plan.json's prior; "
         "scores.json's geometry.goal says which)")
register_metric(Metric("cd", "Chamfer to planned goal", "m", 4, "lower", 0.0, None,
                       description=f"symmetric Chamfer distance of the final clay to {_GOAL}"))
register_metric(Metric("emd", "EMD to planned goal", "m", 4, "lower", 0.0, None,
                       description=f"earth mover's distance of the final clay to {_GOAL}"))
register_metric(Metric("hd", "Hausdorff to planned goal", "m", 4, "lower", 0.0, None,
                       description=f"Hausdorff distance of the final clay to {_GOAL}"))
register_metric(Metric("iou", "IoU with planned goal", "fraction", 3, "higher", 0.0, 1.0,
                       description=f"voxel IoU of the final clay and {_GOAL}"))


def records_of(scores: list[dict]) -> dict[str, Metric]:
    """The metric records the scores.json dicts carry (first seen wins), with the registry's for any
    summary key a file has no record of (files written before records existed)."""
    out: dict[str, Metric] = {}
    for s in scores:
        for name, rec in (s.get("metrics") or {}).items():
            if name not in out:
                out[name] = Metric.from_dict(rec, file=s.get("_file"))
    for m in METRICS:
        out.setdefault(m.name, m)
    return out
