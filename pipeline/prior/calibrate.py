"""Calibration of the template prior's match threshold, and its held-out test on everyday prompts.

Three prompt sets live in pipeline/prior/calibration/:

* ``paraphrases.tsv``: prompt <TAB> template, paraphrases a person would accept as that template;
* ``unmatched.txt``: prompts no template should be accepted for;
* ``everyday_prompts.tsv``: 40 everyday prompts written before the wider library was built (prompt
  <TAB> acceptable templates, or '-' = must be refused). It is never used to choose the threshold.

At a threshold t a prompt is *accepted* when its best template scores >= t (an exact name scores 1).
An accepted prompt is a true positive when its template is one a person would accept, a false
positive otherwise (an unrelated template: the silent failure the threshold exists to stop).
Precision = TP / accepted; recall = TP / prompts that have an acceptable template. The chosen
threshold is the smallest that maximises F_0.5 on the calibration sets (precision weighs twice
recall: a refusal that names the nearest costs the user a word, a wrong shape costs a trial).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from pipeline.common.errors import InputError

CALIBRATION_DIR = Path(__file__).with_name("calibration")
BETA = 0.5  # F-beta's beta: precision counts 1 / BETA^2 = 4 times as much as recall
SWEEP = np.round(np.arange(0.20, 0.901, 0.01), 2)


@dataclass(frozen=True)
class LabelledPrompt:
    """A prompt and the templates a person would accept for it (empty: it must be refused)."""

    prompt: str
    acceptable: tuple[str, ...]
    source: str  # file:line, for error messages and reports


@dataclass(frozen=True)
class Scored:
    prompt: str
    acceptable: tuple[str, ...]
    template: str
    score: float
    nearest: tuple[tuple[str, float], ...]


@dataclass
class Counts:
    threshold: float
    tp: int = 0
    fp: int = 0  # accepted, with a template a person would not accept
    fn: int = 0  # refused, though an acceptable template exists
    tn: int = 0  # refused, and none was acceptable
    positives: int = 0  # prompts with an acceptable template (accepted as another one counts against recall)
    wrong: list[str] = field(default_factory=list)

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 1.0

    @property
    def recall(self) -> float:
        return self.tp / self.positives if self.positives else 1.0

    def f_beta(self, beta: float = BETA) -> float:
        p, r = self.precision, self.recall
        return (1 + beta ** 2) * p * r / (beta ** 2 * p + r) if p + r else 0.0

    def to_dict(self) -> dict:
        return {"threshold": self.threshold, "tp": self.tp, "fp": self.fp, "fn": self.fn, "tn": self.tn,
                "positives": self.positives,
                "precision": round(self.precision, 4), "recall": round(self.recall, 4),
                "f_beta": round(self.f_beta(), 4), "accepted_wrong": list(self.wrong)}


def _lines(path: Path):
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise InputError(f"cannot read the calibration prompts: {e}", file=str(path)) from None
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.rstrip("\n")
        if line.strip() and not line.lstrip().startswith("#"):
            yield n, line


def read_labelled(path: Path, names: set[str] | None = None) -> list[LabelledPrompt]:
    """Prompts of a 'prompt <TAB> templates' file ('-' = none acceptable); template names are checked
    against ``names`` when given."""
    out = []
    for n, line in _lines(path):
        parts = line.split("\t")
        if len(parts) != 2 or not parts[0].strip():
            raise InputError("a calibration line is 'prompt <TAB> templates'", file=f"{path}:{n}", value=line)
        prompt, labels = parts[0].strip(), parts[1].strip()
        acceptable = () if labels == "-" else tuple(s.strip() for s in labels.split(",") if s.strip())
        unknown = [a for a in acceptable if names is not None and a not in names]
        if unknown:
            raise InputError("a calibration line names a template the library does not have",
                             file=f"{path}:{n}", field="templates", value=unknown)
        out.append(LabelledPrompt(prompt, acceptable, f"{path.name}:{n}"))
    return out


def read_unmatched(path: Path) -> list[LabelledPrompt]:
    """Prompts (one per line) that no template should be accepted for."""
    return [LabelledPrompt(line.strip(), (), f"{path.name}:{n}") for n, line in _lines(path)]


def calibration_prompts(folder: Path = CALIBRATION_DIR, names: set[str] | None = None) -> list[LabelledPrompt]:
    """The paraphrases and the unmatched prompts: the threshold's calibration set."""
    return read_labelled(folder / "paraphrases.tsv", names) + read_unmatched(folder / "unmatched.txt")


def everyday_prompts(folder: Path = CALIBRATION_DIR, names: set[str] | None = None) -> list[LabelledPrompt]:
    """The 40 held-out everyday prompts."""
    return read_labelled(folder / "everyday_prompts.tsv", names)


def score_prompts(prior, prompts: list[LabelledPrompt], shown: int = 3) -> list[Scored]:
    """Each prompt's best template and score under ``prior`` (a TemplatePrior)."""
    out = []
    for p in prompts:
        ranked = prior.ranked(p.prompt)
        out.append(Scored(p.prompt, p.acceptable, ranked[0][0], ranked[0][1],
                          tuple((n, round(s, 4)) for n, s in ranked[:shown])))
    return out


def outcome(s: Scored, threshold: float) -> str:
    """What accepting a best template at ``threshold`` does with ``s``: 'tp' (an acceptable template),
    'fp' (another one), 'fn' (refused, though one was acceptable) or 'tn' (refused, none was)."""
    if s.score >= threshold:
        return "tp" if s.template in s.acceptable else "fp"
    return "fn" if s.acceptable else "tn"


def counts_at(scored: list[Scored], threshold: float) -> Counts:
    """The confusion counts of accepting a best template at ``threshold``."""
    c = Counts(threshold=float(threshold))
    for s in scored:
        kind = outcome(s, threshold)
        setattr(c, kind, getattr(c, kind) + 1)
        c.positives += bool(s.acceptable)
        if kind == "fp":
            c.wrong.append(f"{s.prompt!r} -> {s.template} {s.score:.2f}")
    return c


def choose_threshold(scored: list[Scored], sweep=SWEEP, beta: float = BETA) -> Counts:
    """The smallest threshold of ``sweep`` with the best F_beta on ``scored``."""
    best = None
    for t in sweep:
        c = counts_at(scored, float(t))
        if best is None or c.f_beta(beta) > best.f_beta(beta) + 1e-12:
            best = c
    return best


def exact_hits(scored: list[Scored]) -> list[str]:
    """Calibration prompts that reached a template by its exact name (score 1): they do not test the
    embedding and should be reworded."""
    return [s.prompt for s in scored if s.score >= 1.0]


@dataclass
class CalibrationReport:
    threshold_in_use: float
    chosen: dict
    at_threshold_in_use: dict
    sweep: list[dict]
    everyday: dict
    everyday_rows: list[dict]
    exact_in_calibration: list[str]
    n_paraphrases: int
    n_unmatched: int

    def to_dict(self) -> dict:
        return asdict(self)


def everyday_outcome(scored: list[Scored], threshold: float) -> tuple[dict, list[dict]]:
    """The held-out result: accepted-and-acceptable, refused, and silently wrong, with each row."""
    c = counts_at(scored, threshold)
    names = {"tp": "accepted", "fp": "wrong", "fn": "refused_but_had_one", "tn": "refused"}
    rows = [{"prompt": s.prompt, "acceptable": list(s.acceptable) or "-", "template": s.template,
             "score": round(s.score, 4), "outcome": names[outcome(s, threshold)],
             "nearest": [f"{n} {v:.2f}" for n, v in s.nearest]} for s in scored]
    n = len(scored)
    return ({"n": n, "with_acceptable": c.positives, "accepted_acceptable": c.tp, "refused": c.fn + c.tn,
             "wrong": c.fp, "accepted_share": round(c.tp / n, 4) if n else 0.0}, rows)


def calibrate(prior=None, folder: Path = CALIBRATION_DIR) -> CalibrationReport:
    """Sweep the threshold on the calibration prompts and test the threshold in use on the everyday set."""
    from .shapes import TEMPLATES
    from .templates import TemplatePrior

    prior = prior or TemplatePrior()
    names = set(TEMPLATES)
    cal = calibration_prompts(folder, names)
    scored = score_prompts(prior, cal)
    chosen = choose_threshold(scored)
    every = score_prompts(prior, everyday_prompts(folder, names))
    summary, rows = everyday_outcome(every, prior.threshold)
    return CalibrationReport(
        threshold_in_use=prior.threshold,
        chosen=chosen.to_dict(),
        at_threshold_in_use=counts_at(scored, prior.threshold).to_dict(),
        sweep=[{k: v for k, v in counts_at(scored, float(t)).to_dict().items() if k != "accepted_wrong"}
               for t in SWEEP],
        everyday=summary, everyday_rows=rows, exact_in_calibration=exact_hits(scored),
        n_paraphrases=sum(bool(p.acceptable) for p in cal), n_unmatched=sum(not p.acceptable for p in cal))
