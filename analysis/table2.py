"""The paper's Table 2: per shape and for all shapes, mean +- std of CLIP, LLM, H. Prompt, H. Quality
for each source (default: the full pipeline and the human oracle).

CLIP and LLM come from the scores rows (one value per trial: ``summary.clip``, ``summary.llm``);
H. Prompt and H. Quality from the ratings (one value per answer, question ``prompt``/``quality``).
The standard deviation is the population one (ddof=0): the paper's values read that way
(e.g. LLM ratings 2, 2, 3 give 2.33 +- 0.47, where ddof=1 would give 0.58). 'all shapes' pools
every trial or answer of the source. A cell with no data is empty (shown as an en dash); every other
cell shows its n, and a cell of one value shows no spread (a single value has none).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from evaluation.metrics import METRICS
from pipeline.trial.ratings import QUESTION_LABELS, QUESTIONS, shape_order
from pipeline.trial.ratings import source_label as _label

ALL = "all shapes"
SCORE_COLUMNS = ("clip", "llm")  # the paper's Table 2 scores (their labels and digits: evaluation.metrics)
QUESTION_COLUMNS = tuple((q, QUESTION_LABELS[q]) for q in QUESTIONS)
COLUMNS = tuple((m, METRICS.get(m).label) for m in SCORE_COLUMNS) + QUESTION_COLUMNS
DIGITS = {**{m: METRICS.get(m).digits for m in SCORE_COLUMNS}, "prompt": 2, "quality": 2}


@dataclass
class Table2Config:
    """Which sources make the column groups, in order, and how they are titled."""

    sources: tuple[str, ...] = ("pipeline", "oracle")  # source labels as in scores.json / the ratings
    labels: dict = field(default_factory=dict)  # {source: title}; default titles for pipeline, oracle
    ddof: int = 0  # 0: population std, as the paper's table reads


def _stats(values, ddof: int) -> dict:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return {"mean": None, "std": None, "n": 0}
    std = float(v.std(ddof=ddof)) if len(v) >= 2 else None  # one value has no spread: not '± 0.00'
    return {"mean": float(v.mean()), "std": std, "n": int(len(v))}


def build(scores=None, ratings=None, config: Table2Config | None = None) -> list[dict]:
    """Rows of Table 2: [{"shape", "<source>": {"clip": {"mean", "std", "n"}, "llm", "prompt", "quality"}}].

    ``scores``: summary rows (DataFrame with shape, source, clip, llm) or None.
    ``ratings``: validated ratings (DataFrame with shape, source, question, rating) or None.
    Shapes: the paper's eight first, in its order, then the others as first seen (scores, then ratings);
    'all shapes' is last.
    """
    cfg = config or Table2Config()
    shapes: list[str] = []
    for df in (scores, ratings):
        if df is not None:
            for s in df["shape"].astype(str):
                if s not in shapes:
                    shapes.append(s)
    rows = []
    for shape in shape_order(shapes) + [ALL]:
        row: dict = {"shape": shape}
        for source in cfg.sources:
            cells = {}
            for key, _ in COLUMNS:
                if key in ("clip", "llm"):
                    df = scores
                    vals = [] if df is None else _select(df, shape, source)[key]
                else:
                    df = ratings
                    if df is None:
                        vals = []
                    else:
                        sel = _select(df, shape, source)
                        vals = sel.loc[sel["question"] == key, "rating"]
                cells[key] = _stats(vals, cfg.ddof)
            row[source] = cells
        rows.append(row)
    return rows


def _select(df, shape: str, source: str):
    mask = df["source"].astype(str) == source
    if shape != ALL:
        mask &= df["shape"].astype(str) == shape
    return df[mask]


DEFAULT_SOURCES = ("pipeline", "oracle")
SOURCES_WHEN_PRESENT = ("human",)  # recorded human trials join the table whenever the inputs have them


def default_sources(present) -> tuple[str, ...]:
    """The column groups when none are named: the full pipeline, the simulated oracle, and the human
    oracle when ``present`` (the sources found in the inputs) holds it."""
    present = {str(s) for s in present}
    return DEFAULT_SOURCES + tuple(s for s in SOURCES_WHEN_PRESENT if s in present)


def source_label(cfg: Table2Config, source: str) -> str:
    """The column-group title of ``source``."""
    return _label(source, cfg.labels)


def _cell(c: dict, key: str, pm: str, n_fmt: str = " (n={n})") -> str:
    if c["mean"] is None:
        return "–"
    d = DIGITS[key]
    body = f"{c['mean']:.{d}f}" if c["std"] is None else f"{c['mean']:.{d}f}{pm}{c['std']:.{d}f}"
    return body + n_fmt.format(n=c["n"])


def to_csv(rows: list[dict], path, config: Table2Config | None = None) -> None:
    """Write one line per shape with <source>_<metric>_{mean,std,n} columns (full precision).

    ``path`` is a file path or an open text file (e.g. sys.stdout).
    """
    import contextlib
    import csv

    cfg = config or Table2Config()
    header = ["shape"] + [f"{s}_{k}_{x}" for s in cfg.sources for k, _ in COLUMNS for x in ("mean", "std", "n")]
    opened = open(path, "w", newline="") if isinstance(path, (str, Path)) else contextlib.nullcontext(path)
    with opened as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            line = [r["shape"]]
            for s in cfg.sources:
                for k, _ in COLUMNS:
                    c = r[s][k]
                    line += ["" if c["mean"] is None else repr(c["mean"]),
                             "" if c["std"] is None else repr(c["std"]), c["n"]]
            w.writerow(line)


def to_grid(rows: list[dict], config: Table2Config | None = None, pm: str = " ± ") -> tuple[list[str], list[list[str]]]:
    """(header, body) of display strings: mean ± std (n) per source and measure."""
    cfg = config or Table2Config()
    head = ["Shape"] + [f"{source_label(cfg, s)}: {name}" for s in cfg.sources for _, name in COLUMNS]
    body = [[r["shape"]] + [_cell(r[s][k], k, pm) for s in cfg.sources for k, _ in COLUMNS] for r in rows]
    return head, body


def grid_markdown(header: list[str], body: list[list[str]], bold_first: bool = False) -> str:
    """A GitHub Markdown table from display strings (first column left-aligned, the rest right)."""
    esc = lambda t: str(t).replace("|", "\\|")
    lines = ["| " + " | ".join(map(esc, header)) + " |",
             "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    for row in body:
        cells = [esc(c) for c in row]
        if bold_first and cells:
            cells[0] = f"**{cells[0]}**"
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def to_markdown(rows: list[dict], config: Table2Config | None = None) -> str:
    """A GitHub Markdown table, mean ± std, one column group per source."""
    return grid_markdown(*to_grid(rows, config), bold_first=True)


_TEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "_": r"\_", "#": r"\#", "$": r"\$",
        "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def _tex(text: str) -> str:
    return "".join(_TEX.get(ch, ch) for ch in text)


TEX_N = " {{\\scriptsize ($n$={n})}}"  # a cell's n, small, after mean $\\pm$ std


def to_latex(rows: list[dict], config: Table2Config | None = None, caption: str | None = None) -> str:
    """A booktabs table like the paper's Table 2 (needs \\usepackage{booktabs})."""
    cfg = config or Table2Config()
    k = len(COLUMNS)
    caption = caption or ("Full pipeline evaluations: mean $\\pm$ population std (ddof=0) and the number of "
                          "values $n$ per cell. CLIP is a cosine similarity; the human evaluations (H.) and LLM "
                          "ratings are between 1 and 5.")
    out = ["\\begin{table*}[t]", "\\centering", f"\\caption{{{caption}}}\\label{{tab:pipeline_eval}}",
           "\\begin{tabular}{l" + "r" * (k * len(cfg.sources)) + "}", "\\toprule"]
    groups = " & ".join(f"\\multicolumn{{{k}}}{{c}}{{\\textbf{{{_tex(source_label(cfg, s))}}}}}" for s in cfg.sources)
    out.append(f" & {groups} \\\\")
    out.append("".join(f"\\cmidrule(lr){{{2 + i * k}-{1 + (i + 1) * k}}}" for i in range(len(cfg.sources))))
    names = " & ".join(f"{name} $\\uparrow$" for _ in cfg.sources for _, name in COLUMNS)
    out.append(f"Shape & {names} \\\\")
    out.append("\\midrule")
    for r in rows:
        if r["shape"] == ALL:
            out.append("\\midrule")
        cells = " & ".join(_cell(r[s][key], key, " $\\pm$ ", TEX_N).replace("–", "--")
                           for s in cfg.sources for key, _ in COLUMNS)
        out.append(f"\\textbf{{{_tex(r['shape'])}}} & {cells} \\\\")
    out += ["\\bottomrule", "\\end{tabular}", "\\end{table*}"]
    return "\n".join(out) + "\n"
