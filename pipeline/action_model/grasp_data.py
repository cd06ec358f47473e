"""The grasp dataset: (state, action, next state) tuples from grasps executed in the clay world.

Each *episode* builds one clay shape in a fresh world -- a planner template (``pipeline.prior``) or
a random supported stack of cells --, optionally presses it (``presses_per_shape``, as the pipeline's
refinement does first), and then executes ``grasps_per_shape`` steps in turn, each
aimed at the clay: a random cluster, its centroid plus Gaussian noise, rz uniform in
[-rz_limit, rz_limit] * pi/2, and d a random fraction of the clay's local width along the closing
axis (so the fingers always squeeze). The step mix (``small_grasp_share``, ``press_share``) makes
some steps small grasps (d close to the local width: a few mm of change, the size of a refinement
move) or presses (pads at the cluster, a few mm below the clay's top); each tuple records its
``kind`` (large, small, press), and a press is stored in the 5D layout with d the closed width. Before and after each grasp the world is observed and
perceived (10 clusters x 256 points, the second perception warm-started from the first); the
*selected* cluster is the one whose centroid is nearest the grasp point, and the same region after
the grasp (``next_selected``) the re-perceived cluster whose centroid is nearest the selected one's
(the order rule may renumber a squashed region).

On disk (``OUT/``): ``collect.json`` (config and command), ``shards/ep_NNNNN.npz`` one per episode
(clusters stored as float16, ~0.03 mm resolution), written atomically so a killed collection resumes
at the first missing episode. Splits are by clay shape (global geometry): a shape id is hashed to
train / val / test, so every tuple of one geometry lands in one split and test shapes are never seen
in training; the templates of the synthetic-goal experiment are never collected at all.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from pipeline.common.config import from_dict, to_dict
from pipeline.common.errors import InputError
from pipeline.common.executors import EXECUTORS, TaskFailed
from pipeline.common.io import read_json, write_json
from pipeline.common.seeding import make_rng
from pipeline.world.base import ACTION_BOUNDS, DEFAULT_PRESET, GRID_CELLS, Grasp, normalize_actions, wrap_rz
from pipeline.world.limits import world_limits

# The unseen shapes of the synthetic-goal experiment (paper: circle, triangle, column, star, cube),
# by their template names in pipeline.prior ('ring' is the prior's circle).
GOAL_SHAPES = ("ring", "triangle", "column", "star", "cube")
SPLITS = ("train", "val", "test")


@dataclass
class CollectConfig:
    """How the grasp dataset is collected (saved as collect.json next to the shards)."""

    preset: str = DEFAULT_PRESET  # clay world preset (ci, default, fine)
    world: str = "sim"  # the clay world by registry name (pipeline.world.WORLDS)
    n: int = 1000  # tuples wanted (episodes = ceil(n / grasps_per_shape))
    grasps_per_shape: int = 4  # grasps executed in turn on each built shape, one tuple each
    # presses before the grasps (where the world can press), as the pipeline's refinement presses first:
    # each at a random cluster's centroid, pads turned at random, down to press_fraction of its local top
    presses_per_shape: int = 0
    press_fraction: tuple[float, float] = (0.5, 0.9)
    template_fraction: float = 0.4  # share of episodes that start from a prior template
    random_cells: tuple[int, int] = (6, 16)  # balls in a random stack (inclusive range)
    aim_noise: float = 0.003  # metres, std of the grasp point around the cluster centroid
    d_fraction: tuple[float, float] = (0.35, 0.85)  # d as a fraction of the local width
    # the width d is a fraction of: 'clay' (the clay's local width along the closing axis, as the first
    # collections) or 'cluster' (the selected cluster's own extent along it: one region's squeeze, what a
    # sub-goal asks of one cluster)
    width_of: str = "clay"
    rz_limit: float = 0.8  # rz ~ U(-rz_limit, rz_limit) * pi/2 (keeps clear of the +-pi/2 wrap)
    # The step mix: each step is a small grasp with probability small_grasp_share, a press with
    # press_share, else the large grasp above (d_fraction). Both 0 (the default): every step a large
    # grasp, drawn exactly as the first collections drew them.
    small_grasp_share: float = 0.0
    small_d_fraction: tuple[float, float] = (0.85, 1.0)  # a small grasp's d as a fraction of the local width
    press_share: float = 0.0
    # a press step: pads at a cluster's centroid (aim noise), turned at random, down to this fraction of
    # the clay's top under the pads (a refinement press: a few mm off the top)
    step_press_fraction: tuple[float, float] = (0.6, 0.95)
    max_tries: int = 20  # draws per grasp before the step is given up
    held_out: tuple[str, ...] = GOAL_SHAPES  # templates never collected
    val_fraction: float = 0.15  # share of shape ids in val
    test_fraction: float = 0.15  # share of shape ids in test
    seed: int = 0  # every random choice (shapes, grasps, world, perception) derives from it

    def validate(self) -> "CollectConfig":
        if self.n < 1 or self.grasps_per_shape < 1:
            raise InputError("n and grasps_per_shape must be at least 1", field="n", value=self.n)
        lo, hi = self.random_cells
        if not 1 <= lo <= hi <= GRID_CELLS ** 3:
            raise InputError(f"random_cells must be 1 <= lo <= hi <= {GRID_CELLS ** 3}", field="random_cells",
                             value=list(self.random_cells))
        if not 0 < self.d_fraction[0] <= self.d_fraction[1] <= 1.0:
            raise InputError("d_fraction must satisfy 0 < lo <= hi <= 1", field="d_fraction",
                             value=list(self.d_fraction))
        if self.presses_per_shape < 0 or not 0 < self.press_fraction[0] <= self.press_fraction[1] < 1.0:
            raise InputError("presses_per_shape must be >= 0 and 0 < press_fraction lo <= hi < 1",
                             field="press_fraction", value=[self.presses_per_shape, *self.press_fraction])
        shares = (self.small_grasp_share, self.press_share)
        if min(shares) < 0 or sum(shares) > 1:
            raise InputError("small_grasp_share and press_share must be >= 0 with a sum <= 1",
                             field="press_share", value=list(shares))
        for name in ("small_d_fraction", "step_press_fraction"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi <= 1.0:
                raise InputError(f"{name} must satisfy 0 < lo <= hi <= 1", field=name, value=[lo, hi])
        if self.width_of not in ("clay", "cluster"):
            raise InputError("width_of must be 'clay' or 'cluster'", field="width_of", value=self.width_of)
        if not 0 < self.rz_limit <= 1.0:
            raise InputError("rz_limit must be in (0, 1]", field="rz_limit", value=self.rz_limit)
        if not 0 <= self.val_fraction + self.test_fraction < 1:
            raise InputError("val_fraction + test_fraction must be in [0, 1)", field="val_fraction")
        return self

    @property
    def n_episodes(self) -> int:
        return math.ceil(self.n / self.grasps_per_shape)


# --- shapes ----------------------------------------------------------------------------------------

def template_names() -> list[str]:
    """Names of the planner's shape templates (empty when pipeline.prior is not available)."""
    try:
        from pipeline.prior.shapes import TEMPLATES
    except ImportError:
        return []
    return sorted(TEMPLATES)


def template_occupancy(name: str) -> np.ndarray:
    """(5, 5, 5) bool occupancy of a prior template at its default parameters."""
    return _template_occupancy(name).copy()


@functools.lru_cache(maxsize=None)
def _template_occupancy(name: str) -> np.ndarray:
    from pipeline.prior.base import grid_to_metres, voxelize
    from pipeline.prior.shapes import TEMPLATES, Lattice

    if name not in TEMPLATES:
        raise InputError(f"unknown shape template '{name}'. Available: {', '.join(sorted(TEMPLATES))}")
    t = TEMPLATES[name]
    lat = Lattice()
    mask = t.build(lat, dict(t.defaults))
    return voxelize(grid_to_metres(lat.points()[mask]))


def random_stack(rng: np.random.Generator, n_cells: int) -> np.ndarray:
    """A random connected, supported occupancy of ``n_cells`` cells: (5, 5, 5) bool.

    Grown from a cell on the table near the centre; each new cell is empty, face-adjacent to the
    shape, and supported (k = 0 or the cell below occupied).
    """
    occ = np.zeros((GRID_CELLS,) * 3, bool)
    occ[rng.integers(1, GRID_CELLS - 1), rng.integers(1, GRID_CELLS - 1), 0] = True
    steps = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1))
    while occ.sum() < n_cells:
        cand = set()
        for i, j, k in np.argwhere(occ):
            for di, dj, dk in steps:
                c = (i + di, j + dj, k + dk)
                if all(0 <= v < GRID_CELLS for v in c) and not occ[c] and (c[2] == 0 or occ[c[0], c[1], c[2] - 1]):
                    cand.add(c)
        if not cand:
            break
        cand = sorted(cand)
        occ[cand[int(rng.integers(len(cand)))]] = True
    return occ


def placement_order(occ: np.ndarray) -> list[tuple[int, int, int]]:
    """Cells of an occupancy bottom-up (k, then i, then j), so each rests on what is below."""
    idx = np.argwhere(occ)
    order = np.lexsort((idx[:, 1], idx[:, 0], idx[:, 2]))
    return [tuple(int(v) for v in idx[n]) for n in order]


def supported(occ: np.ndarray) -> bool:
    """True when every occupied cell is on the table or on an occupied cell."""
    occ = np.asarray(occ, bool)
    return bool(np.all(~occ[:, :, 1:] | occ[:, :, :-1]))


def shape_id_of(kind: str, occ: np.ndarray, name: str = "") -> str:
    """'template:NAME' or 'random:HEX' (the hex of the packed occupancy, so equal geometries match)."""
    if kind == "template":
        return f"template:{name}"
    return "random:" + np.packbits(np.asarray(occ, bool).ravel()).tobytes().hex()


def split_of(shape_id: str, cfg: CollectConfig) -> str:
    """'train', 'val' or 'test' for a shape id: a seeded hash, so one geometry is in one split only."""
    if shape_id.startswith("template:") and shape_id.split(":", 1)[1] in cfg.held_out:
        return "test"
    h = hashlib.sha256(f"{cfg.seed}:{shape_id}".encode()).digest()
    u = int.from_bytes(h[:8], "little") / 2.0 ** 64
    if u < cfg.test_fraction:
        return "test"
    return "val" if u < cfg.test_fraction + cfg.val_fraction else "train"


def episode_shape(cfg: CollectConfig, episode: int) -> tuple[str, np.ndarray]:
    """The shape id and occupancy of an episode (deterministic in seed and episode)."""
    rng = make_rng(cfg.seed, "collect-shape", episode)
    names = [n for n in template_names() if n not in cfg.held_out and supported(_template_occupancy(n))
             and _template_occupancy(n).any()]  # a template the balls cannot stand as (ball) is skipped
    if names and rng.random() < cfg.template_fraction:
        name = names[int(rng.integers(len(names)))]
        return shape_id_of("template", template_occupancy(name), name), template_occupancy(name)
    occ = random_stack(rng, int(rng.integers(cfg.random_cells[0], cfg.random_cells[1] + 1)))
    return shape_id_of("random", occ), occ


# --- the world, behind small adapters --------------------------------------------------------------

def make_world(preset: str, seed: int, world: str = "sim"):
    """A fresh clay world ``world`` (registry name) of ``preset``, through pipeline.world.make_world."""
    from pipeline.world.base import make_world as make

    return make(world, preset=preset, seed=seed)


def build_shape(world, occ: np.ndarray) -> None:
    """Place one ball per occupied cell, bottom-up."""
    for cell in placement_order(occ):
        world.place_ball(cell)


def perceive_clusters(world, seed: int, previous=None):
    """Observe and perceive: the Perceived object (clusters (10, 256, 3), centroids, clay)."""
    from pipeline.perception import perceive

    capture = world.observe()
    if previous is not None:
        try:
            return perceive(capture, seed=seed, previous=previous)
        except ValueError:  # a warm start that empties a cluster (NaN centre): cluster afresh instead
            pass
    return perceive(capture, seed=seed)


def local_width(clay: np.ndarray, point: np.ndarray, rz: float, band: float = 0.004) -> float:
    """Extent (m) of the clay along the closing axis (cos rz, sin rz, 0) within a band around ``point``.

    clay: (M, 3) metres. Points within ``band`` of the closing line (perpendicular horizontally and in
    z) count; falls back to a wider band, then to the whole clay, when too few points are near.
    """
    clay = np.asarray(clay, np.float64)
    u = np.array([math.cos(rz), math.sin(rz), 0.0])
    v = np.array([-u[1], u[0], 0.0])
    rel = clay - point
    for b in (band, 2 * band, 4 * band):
        near = (np.abs(rel @ v) < b) & (np.abs(rel[:, 2]) < b)
        if near.sum() >= 5:
            t = rel[near] @ u
            return float(t.max() - t.min())
    t = rel @ u
    return float(t.max() - t.min())


def d_reference_width(width_of: str, clay: np.ndarray, cluster: np.ndarray, point: np.ndarray, rz: float) -> float:
    """What a grasp's d is a fraction of (``CollectConfig.width_of``), m: the clay's (M, 3) ``local_width``
    through ``point`` along the closing axis ('clay'), or the cluster's (P, 3) own horizontal extent along
    it ('cluster')."""
    if width_of == "cluster":
        return float(np.ptp(np.asarray(cluster, np.float64)[:, :2] @ np.array([math.cos(rz), math.sin(rz)])))
    return local_width(clay, point, rz)


def sample_grasp(clusters: np.ndarray, clay: np.ndarray, cfg: CollectConfig,
                 rng: np.random.Generator, *, z_min: float = 0.0, d_max: float | None = None,
                 d_fraction: tuple[float, float] | None = None) -> tuple[Grasp, int]:
    """A grasp aimed at the clay and its selected cluster (nearest centroid to the grasp point).

    clusters: (K, P, 3), clay: (M, 3) metres. The grasp lies inside ACTION_BOUNDS, with z >= z_min
    (the world's lowest safe grasp height) and d below d_max (its open width); d is a fraction
    (``d_fraction``, default ``cfg.d_fraction``) of the local width.
    """
    k = int(rng.integers(len(clusters)))
    centroids = clusters.mean(1)
    target = centroids[k] + rng.normal(0.0, cfg.aim_noise, size=3)
    rz = float(rng.uniform(-cfg.rz_limit, cfg.rz_limit) * math.pi / 2)
    width = d_reference_width(cfg.width_of, clay, clusters[k], target, rz)
    d = float(rng.uniform(*(d_fraction or cfg.d_fraction))) * width
    lo = {key: b[0] for key, b in ACTION_BOUNDS.items()}
    hi = {key: b[1] for key, b in ACTION_BOUNDS.items()}
    g = Grasp(x=float(np.clip(target[0], lo["x"], hi["x"])), y=float(np.clip(target[1], lo["y"], hi["y"])),
              z=float(np.clip(target[2], max(lo["z"], z_min), hi["z"])), rz=wrap_rz(rz),
              d=float(np.clip(d, lo["d"], min(hi["d"], 0.999 * d_max) if d_max else hi["d"])))
    sel = int(np.argmin(((centroids - g.as_array()[:3]) ** 2).sum(1)))
    return g.validate(), sel


# --- one episode -----------------------------------------------------------------------------------

def execute_sampled_grasp(world, clusters: np.ndarray, clay: np.ndarray, cfg: CollectConfig,
                          rng: np.random.Generator, limits: dict,
                          d_fraction: tuple[float, float] | None = None) -> tuple[Grasp | None, int, int]:
    """Draw grasps (``sample_grasp``) until ``world`` executes one, at most ``cfg.max_tries`` draws:
    (the executed grasp, its selected cluster, draws the world refused); the grasp is None (and the
    cluster -1) when every draw was refused."""
    return _execute_drawn(lambda: sample_grasp(clusters, clay, cfg, rng, d_fraction=d_fraction, **limits),
                          world.grasp, cfg.max_tries)


def _execute_drawn(draw: Callable[[], tuple], execute: Callable, max_tries: int) -> tuple:
    """Call ``draw()`` -> (action, selected cluster) and ``execute(action)`` until the world accepts one,
    at most ``max_tries`` draws: (the executed action or None, its selected cluster or -1, draws the world
    refused with InputError, e.g. fingertips that would hit the table)."""
    refused = 0
    for _try in range(max_tries):
        action, sel = draw()
        try:
            execute(action)
        except InputError:
            refused += 1
            continue
        return action, sel, refused
    return None, -1, refused


# A press step is stored in the 5D action layout: (x, y, z, rz) of the Press, d = the closed fingers'
# width (ACTION_BOUNDS' lowest d), and the step's primitive says which it is.
PRIMITIVES = ("grasp", "press")
STEP_KINDS = ("large", "small", "press")  # large grasp, small grasp, press
PRESS_D = ACTION_BOUNDS["d"][0]
PRESS_DIMS = 4  # a press is scored on (x, y, z, rz) only: its d is the closed width, not a prediction
PAD_RADIUS = 0.0075  # metres: the clay under the pads when finding the top a press starts from


def clay_top(clay: np.ndarray, x: float, y: float, radius: float = PAD_RADIUS, default: float | None = None) -> float:
    """Height (m) of the highest clay point within ``radius`` of (x, y) horizontally (``default``, or the
    whole clay's top when that is None, when none is that near)."""
    clay = np.asarray(clay, np.float64)
    near = np.hypot(clay[:, 0] - x, clay[:, 1] - y) < radius
    if near.any():
        return float(clay[near, 2].max())
    return float(clay[:, 2].max()) if default is None else float(default)


def sample_press(clusters: np.ndarray, clay: np.ndarray, cfg: CollectConfig, rng: np.random.Generator):
    """A press aimed at a random cluster: pads centred on its centroid plus aim noise (x, y), turned
    uniformly, down to ``cfg.step_press_fraction`` of the clay's top there. Returns (Press, selected
    cluster: the centroid nearest the pads' bottom point (x, y, z))."""
    from pipeline.world.base import PRESS_BOUNDS, Press

    k = int(rng.integers(len(clusters)))
    centroids = np.asarray(clusters, np.float64).mean(1)
    x, y = centroids[k, :2] + rng.normal(0.0, cfg.aim_noise, size=2)
    x, y = (float(np.clip(v, *PRESS_BOUNDS[key])) for v, key in ((x, "x"), (y, "y")))
    rz = wrap_rz(float(rng.uniform(-math.pi / 2, math.pi / 2)))
    z = float(np.clip(float(rng.uniform(*cfg.step_press_fraction)) * clay_top(clay, x, y), *PRESS_BOUNDS["z"]))
    press = Press(x, y, z, rz).validate()
    return press, match_cluster(centroids, np.array([x, y, z]))


def execute_sampled_press(world, clusters: np.ndarray, clay: np.ndarray, cfg: CollectConfig,
                          rng: np.random.Generator):
    """Draw presses (``sample_press``) until ``world`` executes one (``cfg.max_tries`` draws at most):
    (the press or None, its selected cluster or -1, draws refused)."""
    return _execute_drawn(lambda: sample_press(clusters, clay, cfg, rng), world.press, cfg.max_tries)


def step_kind(cfg: CollectConfig, rng: np.random.Generator, can_press: bool) -> str:
    """The next step's kind ('large', 'small', 'press') by the config's shares; no draw at all when both
    shares are 0 (so the first collections' random streams are unchanged). A world that cannot press
    gets a large grasp where a press was drawn."""
    if cfg.small_grasp_share == 0 and cfg.press_share == 0:
        return "large"
    u = float(rng.random())
    if u < cfg.press_share:
        return "press" if can_press else "large"
    return "small" if u < cfg.press_share + cfg.small_grasp_share else "large"


def execute_step(world, clusters: np.ndarray, clay: np.ndarray, cfg: CollectConfig, rng: np.random.Generator,
                 limits: dict, kind: str) -> tuple[np.ndarray | None, int, int]:
    """Execute one step of ``kind``: (its 5D action array or None when every draw was refused, the
    selected cluster, draws refused)."""
    if kind == "press":
        press, sel, refused = execute_sampled_press(world, clusters, clay, cfg, rng)
        if press is None:
            return None, -1, refused
        return np.array([press.x, press.y, press.z, press.rz, PRESS_D]), sel, refused
    d_fraction = cfg.small_d_fraction if kind == "small" else None
    grasp, sel, refused = execute_sampled_grasp(world, clusters, clay, cfg, rng, limits, d_fraction)
    return (None if grasp is None else grasp.as_array()), sel, refused


def match_cluster(centroids: np.ndarray, point: np.ndarray) -> int:
    """Index of the centroid (K, 3) nearest ``point`` (3,)."""
    return int(np.argmin(((np.asarray(centroids) - np.asarray(point)) ** 2).sum(1)))


def press_shape(world, cfg: CollectConfig, rng: np.random.Generator) -> None:
    """``cfg.presses_per_shape`` presses on the built shape: each at a random ball's rest centre (of the
    world's placement record), pads turned at random, down to ``press_fraction`` of the clay's top there."""
    from pipeline.world.base import PRESS_BOUNDS, Press

    balls = [b["rest_centre"] for b in getattr(world, "balls", [])]
    if not balls:
        return
    parts = np.asarray(world.particles(), np.float64)
    for _ in range(cfg.presses_per_shape):
        x, y, _z = balls[int(rng.integers(len(balls)))]
        top = clay_top(parts, x, y, default=0.015)
        z = float(np.clip(rng.uniform(*cfg.press_fraction) * top, *PRESS_BOUNDS["z"]))
        world.press(Press(float(x), float(y), z, wrap_rz(float(rng.uniform(-math.pi / 2, math.pi / 2)))))
        parts = np.asarray(world.particles(), np.float64)


def collect_episode(cfg: CollectConfig, episode: int) -> dict:
    """Build the episode's shape and execute its grasps; returns the shard's arrays (see module doc)."""
    shape_id, occ = episode_shape(cfg, episode)
    rng = make_rng(cfg.seed, "collect-grasp", episode)
    world = make_world(cfg.preset, seed=int(make_rng(cfg.seed, "collect-world", episode).integers(2 ** 31)),
                       world=cfg.world)
    limits = world_limits(world)
    build_shape(world, occ)
    if cfg.presses_per_shape and getattr(world, "can_press", False):
        press_shape(world, cfg, rng)
    per = perceive_clusters(world, seed=int(rng.integers(2 ** 31)))
    states, nexts, actions, selected, next_sel, contact, kinds, refused = [], [], [], [], [], [], [], 0
    can_press = bool(getattr(world, "can_press", False))
    for _ in range(cfg.grasps_per_shape):
        kind = step_kind(cfg, rng, can_press)
        action, sel, n_refused = execute_step(world, np.asarray(per.clusters), np.asarray(per.clay), cfg, rng,
                                              limits, kind)
        refused += n_refused
        if action is None:
            break
        after = perceive_clusters(world, seed=int(rng.integers(2 ** 31)), previous=per)
        states.append(np.asarray(per.clusters, np.float32))
        nexts.append(np.asarray(after.clusters, np.float32))
        actions.append(action)
        kinds.append(kind)
        selected.append(sel)
        # the same region after the grasp: the re-ordered cluster whose centroid is nearest the old one
        next_sel.append(match_cluster(np.asarray(after.clusters).mean(1), np.asarray(per.clusters[sel]).mean(0)))
        contact.append(bool((getattr(world, "last_action", None) or {}).get("contact", True)))
        per = after
    t = len(actions)
    return {
        "state_clusters": np.asarray(states, np.float16).reshape(t, *np.shape(per.clusters)),
        "next_clusters": np.asarray(nexts, np.float16).reshape(t, *np.shape(per.clusters)),
        "actions": np.asarray(actions, np.float64).reshape(t, 5),
        "selected": np.asarray(selected, np.int64),
        "next_selected": np.asarray(next_sel, np.int64),
        "contact": np.asarray(contact, bool),
        "kind": np.array(kinds, dtype="<U5").reshape(t),
        "shape_id": np.array([shape_id] * t),
        "episode": np.full(t, episode, np.int64),
        "step": np.arange(t, dtype=np.int64),
        "occupancy": np.asarray(occ, bool),
        "refused": np.int64(refused),
    }


# --- collection ------------------------------------------------------------------------------------

def shard_path(out: Path, episode: int) -> Path:
    return Path(out) / "shards" / f"ep_{episode:05d}.npz"


def write_shard(path: Path, arrays: dict) -> None:
    """Write one episode's arrays atomically (temp file + rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def _check_manifest(out: Path, cfg: CollectConfig) -> None:
    path = out / "collect.json"
    if not path.exists():
        return
    old = read_json(path).get("config", {})
    mine, defaults = to_dict(cfg), to_dict(CollectConfig())
    # a setting added after a folder was collected counts as its default there (the folder predates it)
    diff = [k for k in mine if k != "n" and _json_norm(old.get(k, defaults[k])) != _json_norm(mine[k])]
    if diff:
        raise InputError(f"this folder was collected with other settings ({', '.join(diff)}); "
                         "use a new --out or the same settings to resume", file=str(path))


def _json_norm(v):
    return list(v) if isinstance(v, (tuple, list)) else v


def collect(cfg: CollectConfig, out: str | Path, *, executor: str = "inline", workers: int = 2,
            per_worker: int = 16, progress: bool = True, command: list[str] | None = None,
            part: tuple[int, int] = (0, 1),
            episode_fn: Callable[[CollectConfig, int], dict] = collect_episode) -> dict:
    """Collect ``cfg.n`` tuples into ``out`` (resumable: episodes with a shard are skipped).

    executor (pipeline.common.executors): 'inline' (this process, one episode after another), 'local'
    (``workers`` processes, ``per_worker`` episodes per fresh process) or 'ray' (one task per episode,
    ``workers`` at a time on a local Ray); each episode is seeded by its index, so the shards are the
    same whatever the executor ('local' and 'ray' need a picklable top-level ``episode_fn``).
    part (i, n): this process takes only episodes e with e % n == i, so n processes can share one
    folder without Ray. Returns a summary: episodes done/skipped, tuples, refused grasps.
    """
    cfg.validate()
    run = EXECUTORS.get(executor)
    i_part, n_part = part
    if not (n_part >= 1 and 0 <= i_part < n_part):
        raise InputError("part must be I/N with 0 <= I < N", field="part", value=f"{i_part}/{n_part}")
    out = Path(out)
    _check_manifest(out, cfg)
    write_json(out / "collect.json", {"config": to_dict(cfg), "executor": executor,
                                      "command": command or sys.argv, "part": f"{i_part}/{n_part}"})
    mine = [e for e in range(cfg.n_episodes) if e % n_part == i_part]
    todo = [e for e in mine if not shard_path(out, e).exists()]
    skipped = len(mine) - len(todo)
    summary = {"episodes": len(mine), "skipped": skipped, "new": 0, "tuples_new": 0, "refused": 0}

    def record(e: int, arrays: dict) -> None:
        write_shard(shard_path(out, e), arrays)
        summary["new"] += 1
        summary["tuples_new"] += int(len(arrays["actions"]))
        summary["refused"] += int(arrays["refused"])

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("collect"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  disable=not progress, transient=False) as bar:
        task = bar.add_task("episodes", total=len(mine), completed=skipped)
        for e, arrays in run(functools.partial(episode_fn, cfg), todo, workers=workers, per_worker=per_worker):
            if isinstance(arrays, TaskFailed):  # the shards written so far stand: the same command resumes
                raise RuntimeError(f"episode {e} was not collected ({arrays.reason}); run the same command "
                                   "again to resume")
            record(e, arrays)
            bar.advance(task)
    tuples = sum(len(np.load(p)["episode"]) for p in sorted((out / "shards").glob("ep_*.npz")))
    summary["tuples"] = tuples
    return summary


# --- the dataset -----------------------------------------------------------------------------------

@dataclass
class GraspDataset:
    """All tuples of a collection: state/next clusters (T, K, P, 3) float32 metres, actions (T, 5)
    physical, selected (T,), shape_id (T,), episode (T,), split (T,) in train/val/test."""

    state_clusters: np.ndarray
    next_clusters: np.ndarray
    actions: np.ndarray
    selected: np.ndarray
    shape_id: np.ndarray
    episode: np.ndarray
    split: np.ndarray
    config: CollectConfig = field(default_factory=CollectConfig)
    next_selected: np.ndarray | None = None  # the selected region's index after the grasp (None: same)
    kind: np.ndarray | None = None  # (T,) step kind: large, small (grasps) or press (None: all large)

    def __post_init__(self):
        if self.next_selected is None:
            self.next_selected = np.asarray(self.selected).copy()
        if self.kind is None:
            self.kind = np.full(len(self.actions), "large", dtype="<U5")

    @property
    def primitive(self) -> np.ndarray:
        """(T,) 'grasp' or 'press' per tuple."""
        return np.where(np.asarray(self.kind) == "press", "press", "grasp")

    def of_primitive(self, name: str) -> "GraspDataset":
        """The tuples of primitive ``name`` ('grasp', 'press'; 'all': every tuple)."""
        if name == "all":
            return self
        if name not in PRIMITIVES:
            raise InputError(f"unknown primitive '{name}'. Available: all, {', '.join(PRIMITIVES)}",
                             field="primitive", value=name)
        return self.subset(self.primitive == name)

    def __len__(self) -> int:
        return len(self.actions)

    def actions_normalized(self) -> np.ndarray:
        """(T, 5) float32 in [-1, 1] by ACTION_BOUNDS."""
        return normalize_actions(self.actions)

    def selected_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """The selected cluster before and after: (T, P, 3) each."""
        i = np.arange(len(self))
        return self.state_clusters[i, self.selected], self.next_clusters[i, self.next_selected]

    def full_pairs(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """The whole clay before and after, per tuple: (K*P, 3) each."""
        for s, n in zip(self.state_clusters, self.next_clusters):
            yield s.reshape(-1, 3), n.reshape(-1, 3)

    def subset(self, mask) -> "GraspDataset":
        m = np.asarray(mask)
        return GraspDataset(self.state_clusters[m], self.next_clusters[m], self.actions[m], self.selected[m],
                            self.shape_id[m], self.episode[m], self.split[m], self.config, self.next_selected[m],
                            self.kind[m])

    def part(self, name: str) -> "GraspDataset":
        """The tuples of split ``name`` (train, val, test)."""
        if name not in SPLITS:
            raise InputError(f"unknown split '{name}'. Available: {', '.join(SPLITS)}")
        return self.subset(self.split == name)

    def initial_states(self) -> np.ndarray:
        """(S, K, P, 3): the state of every tuple (the pre-training set's base clouds draw from these)."""
        return self.state_clusters


def load_dataset(path: str | Path) -> GraspDataset:
    """Read every shard of a collection folder; splits from its collect.json config."""
    path = Path(path)
    manifest = path / "collect.json"
    if not manifest.exists():
        raise InputError("not a grasp dataset folder (no collect.json); make one with `sculpt train collect`",
                         file=str(path))
    cfg = from_dict(CollectConfig, read_json(manifest)["config"], source=str(manifest))
    shards = sorted((path / "shards").glob("ep_*.npz"))
    parts = {k: [] for k in ("state_clusters", "next_clusters", "actions", "selected", "next_selected",
                             "shape_id", "episode", "kind")}
    for s in shards:
        with np.load(s) as z:
            for k in parts:
                if k == "kind":  # shards from before the step mix hold large grasps only
                    parts[k].append(z[k] if k in z else np.full(len(z["actions"]), "large", dtype="<U5"))
                else:
                    parts[k].append(z[k] if k in z else z["selected"])
    if not shards or sum(len(a) for a in parts["actions"]) == 0:
        raise InputError("the dataset has no tuples yet (collection not run or every grasp refused)", file=str(path))
    arr = {k: np.concatenate(v) for k, v in parts.items()}
    split = np.array([split_of(str(s), cfg) for s in arr["shape_id"]])
    return GraspDataset(arr["state_clusters"].astype(np.float32), arr["next_clusters"].astype(np.float32),
                        arr["actions"].astype(np.float64), arr["selected"], arr["shape_id"].astype(str),
                        arr["episode"], split, cfg, arr["next_selected"], arr["kind"].astype("<U5"))
