"""``sculpt report``: one folder with Table 2, Welch tests, alpha with intervals, figures and methods.

The folder holds ``table2.{csv,md,tex}``, ``welch.{json,md}``, ``alpha.json``, ``scores.csv``,
``fits.csv``, ``figures/*.png``, ``report.md``, a self-contained ``report.html`` (figures inlined
as base64 PNG, CSS inline, no scripts or external resources) and ``config.json`` (the full
config, the inputs with their sha256, package versions). Everything is built in a temporary
sibling folder that is renamed at the end, so a failure leaves nothing behind. Parts that need
missing inputs (no ratings, no scores, ratings without shape/source) are left out and the
report says so.
"""

from __future__ import annotations

import base64
import hashlib
import shutil
import tempfile
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.io import dumps, write_json

from . import ratings as ratings_mod
from . import design as design_mod
from . import figures, multiple, scores_table, table2
from .agreement import AlphaConfig, alpha_by_question
from .fits import compute_fits
from .welch import welch_table

# the Welch tests: the Table 2 scores (labels from evaluation.metrics) and the two human questions
MEASURES = tuple((label, "scores", key) for key, label in table2.COLUMNS if key in table2.SCORE_COLUMNS) + \
    tuple((label, "ratings", key) for key, label in table2.QUESTION_COLUMNS)


@dataclass
class ReportConfig:
    """Everything a report is made from; written to config.json in the report folder."""

    out: str  # the report folder to create (e.g. reports/NAME)
    ratings: str | None = None  # ratings CSV (DESIGN.md); None for a scores-only report
    items: str | None = None  # optional items CSV item_id,shape,source for ratings without them
    design: str | None = None  # the survey's design CSV (who was assigned what; survey exports write it)
    scores: list[str] = field(default_factory=list)  # trial directories or scores.json files
    title: str = "claysculpt evaluation report"
    # Table 2's column groups, in order; Welch tests compare the first with each other one. None: pipeline,
    # oracle, and human when the inputs hold recorded human trials (table2.default_sources)
    sources: tuple[str, ...] | None = None
    level: str = "ordinal"  # Krippendorff level of measurement
    bootstrap: int = 1000  # resamples for alpha's interval; 0 skips the bootstrap
    bootstrap_method: str = "hayes-krippendorff"  # or 'units' (unit-level bootstrap)
    seed: int = 0  # seed of the bootstrap
    ci: float = 0.95  # confidence level of every interval
    notes: list[str] = field(default_factory=list)  # extra lines for the methods (e.g. 'ratings are synthetic')
    figures: bool = True  # draw the figures (off: tables and tests only, faster)
    force: bool = False  # replace an existing report folder


def _sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return f"{x:.{digits}f}"


def _fmt_p(p) -> str:
    if p is None:
        return "–"
    return f"{p:.3g}" if p >= 1e-3 else f"{p:.2e}"


def canonical_command(cfg: ReportConfig) -> str:
    """The ``sculpt report`` command line that remakes this report from ``cfg``."""
    import shlex

    parts = ["sculpt", "report"]
    if cfg.ratings:
        parts += ["--ratings", cfg.ratings]
    if cfg.items:
        parts += ["--items", cfg.items]
    if cfg.design:
        parts += ["--design", cfg.design]
    if cfg.scores:
        parts += ["--scores", *cfg.scores]
    parts += ["--out", cfg.out, "--title", cfg.title, *(["--sources", ",".join(cfg.sources)] if cfg.sources else []),
              "--level", cfg.level,
              "--bootstrap", str(cfg.bootstrap), "--method", cfg.bootstrap_method, "--seed", str(cfg.seed),
              "--ci", str(cfg.ci)]
    for note in cfg.notes:
        parts += ["--note", note]
    if not cfg.figures:
        parts.append("--no-figures")
    return shlex.join(parts)


def check_config(cfg: ReportConfig) -> None:
    """Validate settings before anything is read or written."""
    AlphaConfig(level=cfg.level, bootstrap=cfg.bootstrap, method=cfg.bootstrap_method, seed=cfg.seed,
                ci=cfg.ci).check()
    if cfg.sources is not None and (len(cfg.sources) < 2 or len(set(cfg.sources)) != len(cfg.sources)):
        raise InputError("give two or more different sources, e.g. --sources pipeline,oracle", field="--sources",
                         value=",".join(cfg.sources))
    if cfg.ratings is None and not cfg.scores:
        raise InputError("nothing to report: give --ratings, --scores or both")
    if cfg.items is not None and cfg.ratings is None:
        raise InputError("--items maps the items of a ratings table; give --ratings too", field="--items")
    if cfg.design is not None and cfg.ratings is None:
        raise InputError("--design describes a survey's ratings; give --ratings too", field="--design")
    out = Path(cfg.out)
    if out.exists() and not cfg.force:
        raise InputError("already exists; choose another --out or pass --force to replace it", file=str(out))


# --- computations ------------------------------------------------------------------------------------

def alpha_results(ratings, cfg: ReportConfig) -> dict:
    """alpha per question with the report's settings (see agreement.alpha_by_question)."""
    return alpha_by_question(ratings, AlphaConfig(level=cfg.level, bootstrap=cfg.bootstrap,
                                                  method=cfg.bootstrap_method, seed=cfg.seed, ci=cfg.ci),
                             every_method=True)


def comparisons(sources) -> list[tuple[str, str]]:
    """The source pairs the Welch tests compare: the first source against each of the others."""
    return [(sources[0], other) for other in sources[1:]]


def welch_results(scores_df, ratings, cfg: ReportConfig) -> tuple[dict, list[str]]:
    """Welch tests of CLIP, LLM, H. Prompt, H. Quality, pooled and per shape, for each comparison.

    Keys are the measure names (``"H. Prompt"``) when two sources are compared, else
    ``"H. Prompt: pipeline − human"``; the Holm and BH adjustments run over every per-shape test.
    """
    out, notes = {}, []
    pairs = comparisons(cfg.sources)
    for a, b in pairs:
        for name, result in _welch_pair(scores_df, ratings, cfg, [a, b], notes).items():
            out[name if len(pairs) == 1 else f"{name}: {a} − {b}"] = result
    from .multiple import adjust_welch_family

    return adjust_welch_family(out), notes


def _welch_pair(scores_df, ratings, cfg: ReportConfig, levels: list[str], notes: list[str]) -> dict:
    out = {}
    for name, kind, key in MEASURES:
        if kind == "scores":
            df, value = scores_df, key
            if df is not None:  # a score not computed (no weights, ...) is named in the notes, not tested
                df = df[df[value].notna()]
        else:
            df = None if ratings is None else ratings[ratings["question"] == key]
            value = "rating"
        if df is None or df.empty:
            continue
        present = set(df["source"].astype(str))
        missing = [lv for lv in levels if lv not in present]
        if missing:
            notes.append(f"Welch test of {name} ({levels[0]} − {levels[1]}) not computed: no data for source(s) "
                         f"{', '.join(missing)}.")
            continue
        df = df[df["source"].astype(str).isin(levels)]
        out[name] = welch_table(df, value=value, between="source", by="shape", levels=levels, ci=cfg.ci,
                                path=name)
    return out


def repeated_results(ratings, cfg: ReportConfig) -> dict:
    """Rater-paired tests and the mixed model (analysis.repeated) for each comparison with ratings of both."""
    from pipeline.trial.ratings import QUESTIONS

    from .repeated import repeated_measures

    pairs = comparisons(cfg.sources)
    present = set(ratings["source"].astype(str))
    out = {}
    for a, b in pairs:
        if a in present and b in present:
            for q, res in repeated_measures(ratings, a, b, QUESTIONS).items():
                out[q if len(pairs) == 1 else f"{q}: {a} − {b}"] = res
    return out


# --- presentation ------------------------------------------------------------------------------------

def _repeated_section(results: dict) -> dict:
    from pipeline.trial.ratings import QUESTION_LABELS

    head = ["Question", "Shape", "Raters", "Unpaired", "mean diff (a − b)", "sd", "paired t", "df", "p t",
            "p t Holm", "Wilcoxon W", "p W", "p W Holm", "Note"]
    body = []
    mixed_head = ["Question", "a − b", "SE", "95% CI", "z", "p", "var rater", "var item", "var residual",
                  "Answers", "Raters", "Items", "Note"]
    mixed = []
    for key, res in results.items():
        q = key.split(":")[0]
        label = QUESTION_LABELS.get(q, q) + key[len(q):]
        pr = res["paired"]
        for shape, r in [("all shapes", pr["pooled"])] + list(pr["by_shape"].items()):
            body.append([label, shape, str(r["n_raters"]), str(r["raters_without_pair"]), _fmt(r["mean_diff"]),
                         _fmt(r["sd_diff"]), _fmt(r["t"], 2), "–" if r["df"] is None else str(r["df"]),
                         _fmt_p(r["p_t"]), _fmt_p(r.get("p_t_holm")), _fmt(r["wilcoxon_w"], 1),
                         _fmt_p(r["p_wilcoxon"]), _fmt_p(r.get("p_wilcoxon_holm")), r["note"] or ""])
        m = res["mixed"]
        ci = "–" if m["ci_low"] is None else f"[{m['ci_low']:.3f}, {m['ci_high']:.3f}]"
        note = m["note"] or ("; ".join(m["warnings"]) if m["warnings"] else "")
        if m["converged"] is False:
            note = ("did not converge; " + note).strip("; ")
        mixed.append([label, _fmt(m["estimate"]), _fmt(m["se"]), ci, _fmt(m["z"], 2), _fmt_p(m["p"]),
                      _fmt(m["var_rater"]), _fmt(m["var_item"]), _fmt(m["var_residual"]), str(m["n_answers"]),
                      str(m["n_raters"]), str(m["n_items"]), note])
    first = next(iter(results.values()))["paired"]
    return {"id": "repeated", "title": "Rater-aware comparisons (beyond the paper)", "text": [
        f"a = '{first['a']}', b = '{first['b']}'. Every rater rates items of both sources, so their answers are "
        "repeated measures, which the Welch tests above ignore. Paired by rater: each rater's mean rating of a's "
        "items minus their mean of b's, tested with a paired t-test (assumes normal differences) and a Wilcoxon "
        "signed-rank test (assumes symmetric differences; zero differences dropped) over the raters who rated "
        "both; Holm adjusts over the shapes of one question. Mixed model: statsmodels MixedLM, REML, rating ~ 1 + "
        "[source = a], crossed random intercepts for rater and item; the estimate is a − b on the 1..5 scale with "
        "rater leniency and item differences taken out. It treats ratings as interval data with normal residuals "
        "(an ordinal mixed model is the stricter alternative). Also in repeated.json."],
        "tables": [{"title": "Paired by rater", "header": head, "body": body},
                   {"title": "Linear mixed model, all shapes", "header": mixed_head, "body": mixed}],
        "figures": [], "bullets": []}



def _welch_grid(results: dict) -> tuple[list[str], list[list[str]]]:
    head = ["Measure", "Shape", "a", "n a", "mean a ± sd", "b", "n b", "mean b ± sd", "diff (a − b)",
            "CI", "t", "df", "p", "p Holm", "p BH", "Hedges' g", "Note"]
    body = []
    for name, res in results.items():
        entries = [("all shapes", res["pooled"])] + list(res["by_level"].items())
        for shape, r in entries:
            ci = "–" if r["diff_low"] is None else f"[{r['diff_low']:.3f}, {r['diff_high']:.3f}]"
            adj = [_fmt_p(r[k]) if r.get(k) is not None else "–" for k in ("p_holm", "p_bh")]
            body.append([name, shape, r["a"], str(r["n_a"]), f"{_fmt(r['mean_a'])} ± {_fmt(r['std_a'])}",
                         r["b"], str(r["n_b"]), f"{_fmt(r['mean_b'])} ± {_fmt(r['std_b'])}", _fmt(r["diff"]), ci,
                         _fmt(r["t"], 2), _fmt(r["df"], 1), _fmt_p(r["p"]), *adj, _fmt(r["hedges_g"], 2),
                         r["note"] or ""])
    return head, body


def _alpha_grid(results: dict) -> tuple[list[str], list[list[str]]]:
    """alpha per question with both bootstrap intervals side by side (the chosen method's first)."""
    methods = _alpha_methods(results)
    head = ["Question", "Level", "alpha", *[f"CI {BOOT_NAMES.get(m, m)}" for m in methods], "Resamples", "Raters",
            "Units", "Pairable values"]
    body = []
    for q, r in results.items():
        runs = r.get("bootstraps") or ({r["bootstrap"]["method"]: r["bootstrap"]} if r["bootstrap"] else {})
        cis, resamples = [], "not run"
        for m in methods:
            b = runs.get(m)
            if b and b["low"] is not None:
                cis.append(f"[{b['low']:.3f}, {b['high']:.3f}] ({b['ci']:.0%})")
                resamples = str(b["resamples"]) + (f", M = {b['draws_per_resample']}" if b.get("draws_per_resample")
                                                   else "")
            else:
                cis.append("–")
        body.append([q, r["level"], _fmt(r["alpha"]), *cis, resamples, str(r["n_raters"]), str(r["n_units"]),
                     str(r["n_pairable_values"])])
    return head, body


BOOT_NAMES = {"hayes-krippendorff": "Hayes–Krippendorff", "units": "unit resampling"}
ALPHA_INTERVALS = ("Two intervals: Hayes & Krippendorff (2007) resample pairs of pairable values from the observed "
                   "coincidence matrix, holding the expected disagreement fixed, so they reflect the sampling of "
                   "values within these items; unit resampling redraws whole items, so it also reflects which items "
                   "were rated, and is wider when items differ in how much raters agree on them.")


def _alpha_methods(results: dict) -> list[str]:
    first = next(iter(results.values()), None)
    if not first or not first.get("bootstrap"):
        return []
    chosen = first["bootstrap"]["method"]
    return [chosen] + [m for m in (first.get("bootstraps") or {}) if m != chosen]


def _fits_grid(fits) -> tuple[list[str], list[list[str]]]:
    head = ["Metric", "Source", "Shape", "Template", "Slope", "Intercept", "R²", "n"]
    body = [[f.metric, f.source, f.shape, f.template, _fmt(f.slope, 5), _fmt(f.intercept, 4), _fmt(f.r2, 3),
             str(f.n)] for f in fits]
    return head, body


def _markdown(title: str, created_at: str, command: str, notes: list[str], sections: list[dict]) -> str:
    lines = [f"# {title}", "", f"Generated {created_at} by `{command}`.", ""]
    for n in notes:
        lines += [f"> **Note.** {n}", ""]
    for s in sections:
        lines += [f"## {s['title']}", ""]
        for p in s.get("text", []):
            lines += [p, ""]
        for t in s.get("tables", []):
            if t.get("title"):
                lines += [f"### {t['title']}", ""]
            lines += [table2.grid_markdown(t["header"], t["body"]), ""]
        for f in s.get("figures", []):
            lines += [f"![{f['title']}]({f['file']})", "", f"*{f['caption']}*", ""]
        for item in s.get("bullets", []):
            lines.append(f"- {item}")
        if s.get("bullets"):
            lines.append("")
    return "\n".join(lines)


def _html(title: str, created_at: str, command: str, notes: list[str], sections: list[dict]) -> str:
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(Path(__file__).parent / "templates"),
                             autoescape=True, undefined=jinja2.StrictUndefined)
    return env.get_template("report.html").render(title=title, created_at=created_at, command=command,
                                                  notes=notes, sections=sections)


def _methods(cfg: ReportConfig, alpha_res: dict, have_groups: bool, design=None) -> list[str]:
    items = [
        f"Inputs: ratings {cfg.ratings or 'none'}" + (f" with items {cfg.items}" if cfg.items else "")
        + f"; {len(cfg.scores)} scores path(s).",
        f"Sources: {', '.join(cfg.sources)}; the Welch tests compare a = '{cfg.sources[0]}' with b = "
        f"{' and with '.join(repr(b) for _, b in comparisons(cfg.sources))}; differences are a − b.",
        "Table 2: mean ± population standard deviation (ddof=0, as the paper's table reads). CLIP and LLM: one "
        "value per trial (scores.json summary.clip, summary.llm); H. Prompt and H. Quality: one value per answer.",
        f"Welch's unequal-variance t-test (two-sided), Welch–Satterthwaite df, {cfg.ci:.0%} CI of the mean "
        "difference with Welch df, Hedges' g with pooled SD and J = 1 − 3/(4(n_a+n_b)−9); group stds are sample "
        "stds (ddof=1). Human-rating tests treat every answer as one observation (answers by the same rater are "
        "not independent, so their p-values are optimistic).",
        f"Krippendorff's alpha (krippendorff package), level of measurement '{cfg.level}', value domain 1..5 "
        "given explicitly, units = items, raters = rater_id, missing answers allowed; computed per question.",
    ]
    if cfg.bootstrap > 0 and alpha_res:
        items.append(f"Alpha intervals ({cfg.bootstrap} resamples each, seed {cfg.seed}, {cfg.ci:.0%}; the "
                     f"'{cfg.bootstrap_method}' one first and in alpha.json's 'bootstrap'): Hayes & Krippendorff "
                     "(2007), M = min(25 Q, n..(m−1)/2) coincidence-matrix pairs per resample (Q non-zero cells, m "
                     "raters), D_e held at its observed value, interval from KALPHA's order statistics; and unit "
                     "resampling, items drawn with replacement, percentile interval.")
    items.append("Trajectory fits: least squares of score on step over the numbered steps of every trial of a "
                 "shape and source, per prompt template (unfilled); the 'final' entry repeats the last state and is left "
                 "out, as in evaluation.fits.")
    if not have_groups and cfg.ratings:
        items.append("The ratings table has no shape/source columns and no --items mapping was given.")
    if design is not None:
        items.append(f"{design.sentence()} (from {cfg.design}; counts in design.json)")
    items += list(cfg.notes)
    return items


def make_report(cfg: ReportConfig, command: str | None = None) -> Path:
    """Build the report folder ``cfg.out``; returns its path. Bad input raises InputError, writing nothing."""
    check_config(cfg)
    command_given = command is not None
    command = command or canonical_command(cfg)
    ratings = ratings_mod.load_ratings(cfg.ratings, items=cfg.items) if cfg.ratings else None
    scores = scores_table.load_many(cfg.scores) if cfg.scores else []
    scores_df = scores_table.summary_rows(scores) if scores else None
    if cfg.sources is None:  # the default groups, with the human oracle when the inputs hold it
        found = set() if scores_df is None else set(scores_df["source"].astype(str))
        if ratings is not None and "source" in ratings.columns:
            found |= set(ratings["source"].astype(str))
        cfg = replace(cfg, sources=table2.default_sources(found))
        command = command if command_given else canonical_command(cfg)
    steps = scores_table.step_rows(scores) if scores else None
    have_groups = ratings is not None and ratings_mod.has_groups(ratings)
    grouped = ratings if have_groups else None
    design = None
    if cfg.design:
        design = design_mod.summarise(design_mod.load_design(cfg.design), ratings, design_path=cfg.design,
                                      ratings_path=cfg.ratings)

    notes: list[str] = []
    if ratings is None:
        notes.append("No ratings were given: H. Prompt, H. Quality, their Welch tests, Krippendorff's alpha and "
                     "the ratings figure are omitted.")
    elif not have_groups:
        notes.append("The ratings carry no shape and source (give --items items.csv): H. Prompt, H. Quality, "
                     "their Welch tests and the ratings figure are omitted; alpha is reported.")
    if ratings is not None and ratings.attrs.get("attention_rows_dropped"):
        notes.append(f"{ratings.attrs['attention_rows_dropped']} attention-check answers were left out of every "
                     "statistic.")
    present = set() if scores_df is None else set(scores_df["source"].astype(str))
    if grouped is not None:
        present |= set(grouped["source"].astype(str))
    others = sorted(present - set(cfg.sources))
    if others:
        notes.append(f"Source(s) {', '.join(others)} are not among --sources {','.join(cfg.sources)}: left out of "
                     "Table 2, the Welch tests and the ratings figure (alpha and the trajectory fits use them).")
    if not cfg.figures:
        notes.append("Figures were not drawn (--no-figures).")
    if not scores:
        notes.append("No scores were given: CLIP, LLM, their Welch tests and the trajectory fits are omitted.")
    notes += scores_table.missing_scores(scores)  # every missing score, with the reason its trials give

    t2cfg = table2.Table2Config(sources=tuple(cfg.sources))
    t2rows = table2.build(scores_df, grouped, t2cfg) if (scores_df is not None or grouped is not None) else []
    welch_res, welch_notes = welch_results(scores_df, grouped, cfg)
    notes += welch_notes
    alpha_res = alpha_results(ratings, cfg) if ratings is not None else {}
    repeated_res = repeated_results(grouped, cfg) if grouped is not None else {}
    created_at = datetime.now(timezone.utc).isoformat(timespec="seconds")

    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".partial"))
    try:
        sections = _write_parts(tmp, cfg, t2cfg, t2rows, welch_res, alpha_res, grouped, steps, scores_df,
                                repeated_res)
        if scores and cfg.figures:
            grid = figures.sculpture_grid(scores, tmp / "figures" / "sculptures.png", list(cfg.sources))
            if grid is not None:
                sections.insert(0, {"id": "sculptures", "title": "The sculptures", "text": [
                    "The final view of every trial (the image raters see), shape by source; the lowest seed where "
                    "there are several."], "tables": [], "bullets": [],
                    "figures": [_figure(grid, "Final sculptures", "Final iso view of each trial, shape x source.")]})
        sections.append({"id": "methods", "title": "Methods and settings", "text": [],
                         "tables": [], "figures": [], "bullets": _methods(cfg, alpha_res, have_groups, design)})
        if design is not None:
            write_json(tmp / "design.json", {"design": cfg.design, **design.to_dict()})
        versions = report_versions()
        sections.append({"id": "versions", "title": "Package versions", "text": [], "tables": [
            {"title": None, "header": ["Package", "Version"], "body": [[k, v] for k, v in versions.items()]}],
            "figures": [], "bullets": []})
        (tmp / "report.md").write_text(_markdown(cfg.title, created_at, command, notes, sections))
        (tmp / "report.html").write_text(_html(cfg.title, created_at, command, notes, sections))
        inputs = {"ratings": None if not cfg.ratings else {"path": cfg.ratings, "sha256": _sha256(cfg.ratings)},
                  "items": None if not cfg.items else {"path": cfg.items, "sha256": _sha256(cfg.items)},
                  "design": None if not cfg.design else {"path": cfg.design, "sha256": _sha256(cfg.design)},
                  "scores": [{"path": s["_file"], "trial": s["trial"], "sha256": _sha256(s["_file"])} for s in scores]}
        write_json(tmp / "config.json", {"command": command, "config": asdict(cfg), "inputs": inputs,
                                         "versions": versions, "created_at": created_at, "notes": notes})
        for path in [tmp, *tmp.rglob("*")]:
            path.chmod(0o755 if path.is_dir() else 0o644)
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            if old.exists():
                shutil.rmtree(old)
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def report_versions() -> dict[str, str]:
    """Python, platform and the versions of the packages a report depends on."""
    from importlib import metadata

    from pipeline.common.versions import package_versions

    versions = package_versions()
    for name in ("matplotlib", "jinja2"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return versions


def _figure(path: Path, title: str, caption: str) -> dict:
    return {"title": title, "file": f"figures/{path.name}", "caption": caption,
            "base64": base64.b64encode(path.read_bytes()).decode("ascii")}


def _write_parts(tmp: Path, cfg: ReportConfig, t2cfg, t2rows, welch_res, alpha_res, grouped, steps,
                 scores_df, repeated_res=None) -> list[dict]:
    sections: list[dict] = []
    fig_dir = tmp / "figures"
    fig_dir.mkdir()
    if t2rows:
        table2.to_csv(t2rows, tmp / "table2.csv", t2cfg)
        (tmp / "table2.md").write_text(table2.to_markdown(t2rows, t2cfg))
        (tmp / "table2.tex").write_text(table2.to_latex(t2rows, t2cfg))
        head, body = table2.to_grid(t2rows, t2cfg)
        groups = [["", 1]] + [[table2.source_label(t2cfg, s), len(table2.COLUMNS)] for s in t2cfg.sources]
        short = ["Shape"] + [name for _ in t2cfg.sources for _, name in table2.COLUMNS]
        sections.append({"id": "table2", "title": "Table 2: full pipeline evaluations", "text": [
            "Mean ± population std per shape and over all shapes. CLIP: cosine similarity of the final views; "
            "LLM and human ratings (H.) on 1–5. Also in table2.csv, table2.md and table2.tex."],
            "tables": [{"title": None, "header": head, "body": body, "groups": groups, "short_header": short}],
            "figures": [], "bullets": []})
    if scores_df is not None:
        scores_df.to_csv(tmp / "scores.csv", index=False)
    if welch_res:
        (tmp / "welch.json").write_text(dumps(welch_res, indent=2) + "\n")
        head, body = _welch_grid(welch_res)
        (tmp / "welch.md").write_text(table2.grid_markdown(head, body))
        sections.append({"id": "welch", "title": "Welch's t-tests between sources", "text": [
            f"a = '{cfg.sources[0]}', b = {' or '.join(repr(b) for _, b in comparisons(cfg.sources))}; pooled over all shapes and per shape. "
            f"p Holm (family-wise) and p BH (Benjamini-Hochberg, false discovery rate) adjust the raw p over "
            f"{next(iter(welch_res.values()))['multiple_comparisons']['tests']} tests: {multiple.FAMILY}; the "
            "pooled rows are not adjusted. Also in welch.json and welch.md."], "tables": [{"title": None, "header": head, "body": body}],
            "figures": [], "bullets": []})
    if repeated_res:
        (tmp / "repeated.json").write_text(dumps(repeated_res, indent=2) + "\n")
        sections.append(_repeated_section(repeated_res))
    if alpha_res:
        (tmp / "alpha.json").write_text(dumps(alpha_res, indent=2) + "\n")
        head, body = _alpha_grid(alpha_res)
        sections.append({"id": "alpha", "title": "Inter-rater agreement: Krippendorff's alpha", "text": [
            "Per question, units = items. 0 is agreement at chance level, 1 perfect agreement. Also in alpha.json.",
            *([ALPHA_INTERVALS] if len(_alpha_methods(alpha_res)) > 1 else [])],
            "tables": [{"title": None, "header": head, "body": body}], "figures": [], "bullets": []})
    figs = []
    if grouped is not None and cfg.figures:
        p = figures.ratings_bars(grouped, fig_dir / "ratings.png", list(cfg.sources), title=cfg.title)
        figs.append(_figure(p, "Human ratings per shape and source",
                            "Mean human rating per shape and source; error bars ± population std."))
    all_fits = compute_fits(steps)
    if cfg.figures and all_fits:
        for metric in dict.fromkeys(f.metric for f in all_fits):
            p = fig_dir / f"fits_{metric}.png"
            figures.trajectory_fits(steps, p, metric=metric)
            name = figures.METRIC_NAMES.get(metric, metric)
            figs.append(_figure(p, f"{name} trajectory fits",
                                f"{name} score vs step per shape, a least-squares line and a colour per source "
                                "(a marker per prompt template); slopes and R² in the legends and in fits.csv."))
    if all_fits:
        import csv

        with open(tmp / "fits.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["metric", "source", "shape", "template", "slope", "intercept", "r2", "n"])
            for fit in all_fits:
                w.writerow([fit.metric, fit.source, fit.shape, fit.template, fit.slope, fit.intercept, fit.r2, fit.n])
    if figs:
        sections.append({"id": "figures", "title": "Figures", "text": [], "tables": [], "figures": figs,
                         "bullets": []})
    if all_fits:
        head, body = _fits_grid(all_fits)
        sections.append({"id": "fits", "title": "Score-vs-step fits", "text": [
            "Least-squares lines of score on step, numbered steps of all trials of a shape pooled (also in fits.csv)."],
            "tables": [{"title": None, "header": head, "body": body}], "figures": [], "bullets": []})
    return sections

