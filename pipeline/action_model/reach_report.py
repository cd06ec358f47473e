"""reach.md: the tables of a `sculpt train reach` report (reach.json), for a person to read."""

from __future__ import annotations


def _f(v, fmt: str = "{:.1f}") -> str:
    return "n/a" if v is None else fmt.format(v)


def reach_markdown(report: dict) -> str:
    """Markdown tables of a reach report ({"summary", optional "search"}, as `sculpt train reach` writes)."""
    lines = ["# Sub-goal reach", "", f"Trials: {len(report.get('trials', []))}. Command: "
             f"`{' '.join(report.get('command', []))}`", "",
             "## The executed actions (closed loop)", "",
             "Moved: the share of actions after which the selected cluster's region was closer (Chamfer) to its "
             "sub-goal cluster; closer: the median relative fall of that distance.", "",
             "| whose action | n | moved | closer (median) |", "| --- | --- | --- | --- |"]
    for name, s in report["summary"].items():
        lines.append(f"| {name} | {s['n']} | {_f(s['moved_pct'])}% | {_f(s['closer_median_pct'])}% |")
    lines += ["", "Extents (5-95% range) along the axis the modification acts on, across it and along the third "
              "axis: the median change asked and made.", "",
              "| whose action | function | n | asked along | made along | made across | made third |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, s in report["summary"].items():
        if name == "all":
            continue
        for fn, e in s.get("by_function", {}).items():
            lines.append(f"| {name} | {fn} | {e['n']} | {_f(e['asked_axis_pct'], '{:+.1f}')}% | "
                         f"{_f(e['made_axis_pct'], '{:+.1f}')}% | {_f(e['made_across_pct'], '{:+.1f}')}% | "
                         f"{_f(e['made_third_pct'], '{:+.1f}')}% |")
    search = report.get("search") or {}
    grid = {fn: x for fn, x in search.items() if x.get("best_closer_median_pct") is not None}  # the grid was on
    if grid:
        lines += ["", "## The best single action (search)", "",
                  "Each step replayed and a grid of single actions tried from the same state (recorded: the trial's "
                  "own action; any: some candidate moved the cluster closer; best closer: the best candidate's "
                  "relative fall of the distance, median over steps; candidates closer: the share of candidates "
                  "that moved it closer, median over steps).", "",
                  "| sub-goal | n | recorded moved | any moved (grasp / press) | best closer (median) | "
                  "candidates closer | replay matches |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for fn, s in grid.items():
            lines.append(f"| {fn} | {s['n']} | {_f(s['recorded_moved_pct'])}% | {_f(s['any_moved_pct'])}% "
                         f"({_f(s['grasp_any_moved_pct'])}% / {_f(s['press_any_moved_pct'])}%) | "
                         f"{_f(s['best_closer_median_pct'])}% | {_f(s['candidates_closer_median_pct'])}% | "
                         f"{_f(s['recorded_matches_pct'])}% |")
        lines += ["", "The same candidates against the step's modification at other weights:", "",
                  "| sub-goal | weight | n | recorded moved | any moved | best closer (median) |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for fn, s in grid.items():
            for w, x in s.get("other_weights", {}).items():
                lines.append(f"| {fn} | {w} | {x['n']} | {_f(x['recorded_moved_pct'])}% | {_f(x['any_moved_pct'])}% "
                             f"| {_f(x['best_closer_median_pct'])}% |")
    with_sources = {fn: s for fn, s in search.items() if s.get("sources")}
    if with_sources:
        lines += ["", "## Policies from the same states (search sources)", "",
                  "Each source's action for the step's sub-goal from the replayed state (recorded: the trial's "
                  "own; model PATH: a checkpoint; the rules; random: Table 1's Random), measured as the trial's "
                  "action was (moved: closer to the sub-goal than before; closer: median relative fall).", "",
                  "| sub-goal | source | n | moved | closer (median) |", "| --- | --- | --- | --- | --- |"]
        for fn, s in with_sources.items():
            for name, x in s["sources"].items():
                lines.append(f"| {fn} | {name} | {x['n']} | {_f(x['moved_pct'])}% | {_f(x['closer_median_pct'])}% |")
        pairs = [(fn, x) for fn, s in with_sources.items() for x in s.get("paired", [])]
        if pairs:
            lines += ["", "Paired over the steps both acted at (a's closer-% less b's; two-sided Wilcoxon signed-rank "
                      "test of the differences):", "",
                      "| sub-goal | a | b | n | median difference | a better in | p |",
                      "| --- | --- | --- | --- | --- | --- | --- |"]
            for fn, x in pairs:
                lines.append(f"| {fn} | {x['a']} | {x['b']} | {x['n']} | {x['median_diff_pp']:+.1f} pp | "
                             f"{x['a_better_pct']:.0f}% | {_f(x['wilcoxon_p'], '{:.2g}')} |")
        lines += ["", "Replayed recorded actions matching the trials' logged distances: " + ", ".join(
            f"{fn} {_f(s['recorded_matches_pct'])}%" for fn, s in with_sources.items()) + "."]
    return "\n".join(lines) + "\n"
