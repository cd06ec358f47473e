"""How much the collected steps change the clay, beside how much the sub-goal generators ask for.

A model can only reach the changes it was trained on. For each tuple of a grasp dataset the change
is the Chamfer distance between the selected cluster before and the same region after the step
(``GraspDataset.selected_pairs``), by step kind (large grasp, small grasp, press). The requested
changes are the distance between a cluster and its sub-goal: for the paper's synthetic sub-goals
(a random modification of one cluster, as Table 1's goal experiment draws them) on the dataset's own
states, and for the sub-goals a reasoner asked of a real trial (each refinement step's
``cd_to_subgoal_before`` in its action.json). Both are in millimetres. For trials the report adds what
their executed actions made of those requests (``reach``: pipeline.action_model.reach.summarize_reach).

Note the dataset's before and after are two perceptions (two camera-noise draws, the second
warm-started from the first), so a step that changes nothing still shows a floor of sensor and
clustering noise; ``floor_episodes`` measures it in the dataset's world. The requested changes have
no such floor.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.io import read_json
from pipeline.common.seeding import make_rng

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


@dataclass
class ChangesConfig:
    """What ``sculpt train changes`` measures."""

    synthetic_n: int = 400  # synthetic sub-goals drawn on the dataset's states
    weight: tuple[float, float] = (0.3, 0.8)  # their modification weights (Table 1's GoalConfig.weight)
    bins: int = 40  # histogram bins for the overlap and the figure
    # episodes' shapes built in the dataset's world and perceived twice (no step between) to measure the
    # floor a step's change sits on: sensor noise and re-clustering (0: not measured, no world needed)
    floor_episodes: int = 0
    seed: int = 0


def step_changes(ds) -> dict[str, np.ndarray]:
    """CD (mm) between the selected cluster before and after each tuple's step, by kind ('all' too)."""
    from pipeline.geometry.distances import chamfer

    before, after = ds.selected_pairs()
    cd = np.array([chamfer(a, b) for a, b in zip(before, after)], np.float64) * 1000.0
    out = {"all": cd}
    for kind in np.unique(ds.kind):
        out[str(kind)] = cd[np.asarray(ds.kind) == kind]
    return out


def synthetic_requests(ds, cfg: ChangesConfig) -> np.ndarray:
    """CD (mm) from a cluster to its synthetic sub-goal, ``cfg.synthetic_n`` draws on the dataset's states."""
    from pipeline.geometry.distances import chamfer
    from pipeline.geometry.modify import apply_modification
    from pipeline.geometry.pairs import random_modification

    rng = make_rng(cfg.seed, "changes-synthetic")
    states = ds.state_clusters
    out = np.empty(cfg.synthetic_n)
    for i in range(cfg.synthetic_n):
        clusters = np.asarray(states[int(rng.integers(len(states)))], np.float64)
        mod = random_modification(rng, int(rng.integers(len(clusters))), weight_range=tuple(cfg.weight))
        out[i] = chamfer(clusters[mod.cluster], apply_modification(clusters, mod)[mod.cluster])
    return out * 1000.0


def trial_requests(trials: list[str | Path]) -> np.ndarray:
    """CD (mm) from each refinement step's cluster to its sub-goal, read from trial directories
    (``steps/*/action.json``, field ``cd_to_subgoal_before``); a folder that is no trial is an error."""
    out = []
    for t in trials:
        t = Path(t)
        if not (t / "trial.json").exists():
            raise InputError("not a trial directory (no trial.json)", file=str(t))
        for a in sorted((t / "steps").glob("*/action.json")):
            v = read_json(a).get("cd_to_subgoal_before")
            if v is not None:
                out.append(float(v) * 1000.0)
    return np.asarray(out, np.float64)


def perception_floor(ds, cfg: ChangesConfig) -> np.ndarray:
    """CD (mm) between each cluster of a perception and the same region in a second, warm-started
    perception of the unchanged clay (as the collection perceives after a step), over the shapes of
    the dataset's first ``cfg.floor_episodes`` episodes, in its own world and preset."""
    from pipeline.geometry.distances import chamfer

    from .grasp_data import build_shape, episode_shape, make_world, match_cluster, perceive_clusters

    out = []
    for e in range(cfg.floor_episodes):
        _, occ = episode_shape(ds.config, e)
        world = make_world(ds.config.preset, seed=int(make_rng(cfg.seed, "changes-floor", e).integers(2 ** 31)),
                           world=ds.config.world)
        build_shape(world, occ)
        rng = make_rng(cfg.seed, "changes-floor-perceive", e)
        first = perceive_clusters(world, seed=int(rng.integers(2 ** 31)))
        second = perceive_clusters(world, seed=int(rng.integers(2 ** 31)), previous=first)
        a, b = np.asarray(first.clusters), np.asarray(second.clusters)
        out += [chamfer(c, b[match_cluster(b.mean(1), c.mean(0))]) for c in a]
    return np.asarray(out, np.float64) * 1000.0


def quantiles(values: np.ndarray) -> dict:
    """n, mean and the QUANTILES of ``values`` (None where there are none)."""
    v = np.asarray(values, np.float64)
    if not len(v):
        return {"n": 0, "mean": None, **{f"q{int(q * 100):02d}": None for q in QUANTILES}}
    return {"n": int(len(v)), "mean": float(v.mean()),
            **{f"q{int(q * 100):02d}": float(np.quantile(v, q)) for q in QUANTILES}}


def overlap(a: np.ndarray, b: np.ndarray, bins: int = 40) -> float | None:
    """Overlap coefficient of two distributions on common histogram bins: the sum over bins of the
    smaller of the two normalised counts (1: the same distribution, 0: disjoint)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if not len(a) or not len(b):
        return None
    edges = np.linspace(min(a.min(), b.min()), max(a.max(), b.max()) + 1e-12, bins + 1)
    ha = np.histogram(a, edges)[0] / len(a)
    hb = np.histogram(b, edges)[0] / len(b)
    return float(np.minimum(ha, hb).sum())


def within(requests: np.ndarray, changes: np.ndarray, lo: float = 0.05, hi: float = 0.95) -> float | None:
    """Share of ``requests`` inside the [lo, hi] quantile range of ``changes``."""
    r, c = np.asarray(requests), np.asarray(changes)
    if not len(r) or not len(c):
        return None
    a, b = np.quantile(c, [lo, hi])
    return float(((r >= a) & (r <= b)).mean())


def compare(ds, cfg: ChangesConfig, trials: list[str | Path] = ()) -> tuple[dict, dict]:
    """The report (JSON-ready) and the raw arrays {label: mm values} for the figure."""
    steps = step_changes(ds)
    requests = {"synthetic": synthetic_requests(ds, cfg)}
    if trials:
        requests["trials"] = trial_requests(list(trials))
    floor = perception_floor(ds, cfg) if cfg.floor_episodes else None
    report = {
        "config": {"synthetic_n": cfg.synthetic_n, "weight": list(cfg.weight), "bins": cfg.bins,
                   "floor_episodes": cfg.floor_episodes, "seed": cfg.seed},
        "unit": "mm (Chamfer distance)",
        "steps": {k: quantiles(v) for k, v in steps.items()},
        "requests": {k: quantiles(v) for k, v in requests.items()},
        "overlap": {f"{r}~{s}": overlap(rv, sv, cfg.bins) for r, rv in requests.items() for s, sv in steps.items()},
        "requests_within_steps_q05_q95": {f"{r}~{s}": within(rv, sv) for r, rv in requests.items()
                                          for s, sv in steps.items()},
    }
    if floor is not None:
        report["perception_floor"] = quantiles(floor)
    if trials:  # what the trials' executed actions made of those requests (closed loop)
        from .reach import summarize_reach, trial_reach

        report["reach"] = summarize_reach([r for t in trials for r in trial_reach(t)])
    raw = {**{f"step: {k}": v for k, v in steps.items() if k != "all"},
           **{f"requested: {k}": v for k, v in requests.items()}}
    if floor is not None:
        raw["no step (perception floor)"] = floor
    return report, raw


def plot_changes(raw: dict, path: str | Path, bins: int = 40) -> Path:
    """Overlaid step-change and requested-change histograms (density) to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vals = [v for v in raw.values() if len(v)]
    if not vals:
        raise InputError("nothing to plot: no steps and no requests")
    edges = np.linspace(0.0, float(np.quantile(np.concatenate(vals), 0.99)) * 1.05 + 1e-9, bins + 1)
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for label, v in raw.items():
        if len(v):
            ax.hist(np.clip(v, None, edges[-1]), edges, density=True, histtype="step", lw=1.6,
                    label=f"{label} (n={len(v)})")
    ax.set_xlabel("Chamfer distance of the region before -> after / to its sub-goal (mm)")
    ax.set_ylabel("density")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
