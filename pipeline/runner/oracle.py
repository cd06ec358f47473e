"""The oracle sculptor: the paper's human oracle, given the explicit 3D goal.

It follows the same coarse-to-fine process as the pipeline, with an explicit goal: the trial's
goal.ply (the smooth goal, pipeline.prior.goal: the prior's shape with the clay's volume, or a user's
goal file). It places one ball per occupied cell of the prior's shape (of the goal file's cloud),
bottom-up, then refines with grasps and presses chosen by search in the clay world: at each step it
tries candidate actions, and each grasp followed by the press that completes it, on copies of the
world state (snapshot / restore), and executes the plan (one action, or a squeeze and its press over
two steps) that most lowers its objective. Where none lowers it by ``oracle_min_gain`` it looks through a
worse state (``lookahead``): from each of the ``oracle_beam`` best first plans, the best plan the candidates
found there give, executed as one sequence; it stops when no sequence lowers the objective either. The objective (``SearchObjective``) is the Chamfer distance of the clay to the
goal, raised by TOPOLOGY_WEIGHT of itself for each clay piece more than the goal has: the whole-shape
distance barely notices a bridge between two balls, but a sculptor of a one-piece shape joins its
parts. Grasp candidates compare the clay's run with the goal's in the slab the fingertips sweep along
each closing direction (a sculptor thins what is too thick and flattens round flanks against flat
faces); press candidates bring the clay down to the goal's top where clay stands above it (presses
where the goal has nothing would only spread the clay further out). Candidates are taken in turns
across places, so the few simulated per step cover the clay. While the clay is in more pieces than the
goal and no pass has been made, whole-shape join passes (``join_passes``: squeeze every ball of a bar across
it, then press every column along the bar) are candidates too, compared by the objective they reach after
all their actions; the one chosen is made over as many steps as it has actions (each step records the
rest as "then", so an interrupted trial resumes inside it). The search sees the simulator's particles (what
a human sculptor knows of the real clay); the recorded steps go through the same cameras and
perception as the pipeline's.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.common.io import read_json
from pipeline.common.seeding import make_rng
from pipeline.geometry.bars import BAR_ELONGATED, bar_axis
from pipeline.trial import TrialReader, TrialWriter, layout
from pipeline.world.base import ACTION_BOUNDS, CELL_SIZE, PRESS_BOUNDS, Grasp, Press, wrap_rz

from .config import TrialConfig
from .stages import Decision, TrialFailed, coarse_stage, refine_stage
from .steps import Timings

SEARCH_POINTS = 8192  # at most this many points of the clay and of the goal enter the search's distance
TOPOLOGY_WEIGHT = 0.05  # each clay piece beyond the goal's pieces adds this share to the search's distance
GOAL_MIN_SHARE = 0.01  # parts of the goal cloud with fewer than this share of its points are not pieces
SHAPING_TURNS = 8  # closing directions tried at each centre: every 22.5 degrees
FLATTEN = (0.9, 0.8)  # where the goal is as wide as the clay: fingertip distance / clay width
MIN_BAND, MIN_GAP = 0.0025, 0.003  # metres: run_width's least band about the axis and largest gap
GOAL_MARGIN = 0.97  # the goal is "narrower" where its width is under this share of the clay's
PRESS_TURNS = 4  # pad rotations tried at each centre: every 45 degrees
SURFACE_BIN = 0.002  # m, x-y bins of the search objective's height maps
HEIGHT_BIN = 0.0025  # m, x-y bins of the goal's height map
PRESS_EXCESS_MIN = 0.001  # m: a press is tried where clay stands at least this far above the goal's top
PROTECT = 0.003  # m: where the goal under the pad is taller than its median top by more, press to its highest
# the join pass (join_passes), tried while the clay is in more pieces than the goal
PASS_SQUEEZE = 0.55  # the pass's squeeze: fingertip distance as a share of a cell, across the bar
PASS_DEEPER = (0.0, 0.0015)  # m under the goal's top that the pass's presses go (one plan each)


def _subsample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    points = np.asarray(points, np.float64)
    if len(points) <= n:
        return points
    return points[rng.choice(len(points), n, replace=False)]


def goal_distance(particles: np.ndarray, goal: np.ndarray, seed: int = 0) -> float:
    """Chamfer distance (pipeline.geometry.distances.chamfer) of the clay to the goal, each subsampled to
    at most SEARCH_POINTS with a fixed seed so that candidates are compared on equal terms. The clay is
    the simulator's particles, the whole body of it, as a sculptor knows the clay in their hands; no
    sensor noise decides between candidates."""
    from pipeline.geometry.distances import chamfer

    rng = make_rng(seed, "oracle-distance")
    return float(chamfer(_subsample(particles, SEARCH_POINTS, rng), _subsample(goal, SEARCH_POINTS, rng)))


def height_map(points: np.ndarray, origin: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(shape) the highest z of ``points`` (N, 3) m per SURFACE_BIN x-y bin from ``origin`` (2,), 0 where none."""
    p = np.asarray(points, np.float64)
    ij = np.floor((p[:, :2] - origin) / SURFACE_BIN).astype(int)
    keep = (ij >= 0).all(1) & (ij[:, 0] < shape[0]) & (ij[:, 1] < shape[1])
    out = np.zeros(shape)
    np.maximum.at(out, (ij[keep, 0], ij[keep, 1]), np.maximum(p[keep, 2], 0.0))
    return out


class SearchObjective:
    """What the oracle's search lowers: (goal_distance + surface_weight * the RMS difference of the clay's and
    the goal's height maps seen from above, over the bins either covers) * (1 + TOPOLOGY_WEIGHT * extra
    pieces), where extra pieces are the clay's pieces (pipeline.geometry.pieces with the world's coupling
    link, pipeline.world.coupling: clay the simulator moves as one body is one piece; fragments under a
    tenth of a ball ignored) beyond the goal's own (parts under GOAL_MIN_SHARE of its points ignored). The
    height-map term is what a viewer sees from above: the whole-shape distance barely notices a ball's dome
    and the valley beside it, the height map does (a sculptor smooths the surface, not only the volume)."""

    def __init__(self, goal: np.ndarray, world_config, seed: int = 0, surface_weight: float = 0.0):
        from pipeline.geometry.pieces import count_pieces
        from pipeline.world.coupling import coupling_link

        self.goal, self.seed = np.asarray(goal, np.float64), seed
        self.surface_weight = float(surface_weight)
        margin = 0.02  # m around the goal's footprint: clay spread beyond it still counts
        self.origin = self.goal[:, :2].min(0) - margin
        self.shape = tuple(int(v) for v in np.ceil((self.goal[:, :2].max(0) + margin - self.origin) / SURFACE_BIN))
        self.goal_map = height_map(self.goal, self.origin, self.shape)
        self.link = coupling_link(world_config)
        self.min_points = max(1, round(0.1 * world_config.particles_per_ball))
        # the goal's stray samples (a pyramid's goal has a dozen single points a link apart) are no pieces
        self.goal_pieces = count_pieces(self.goal, self.link, max(1, round(GOAL_MIN_SHARE * len(self.goal))))

    def pieces(self, particles: np.ndarray) -> int:
        from pipeline.geometry.pieces import count_pieces

        return count_pieces(particles, self.link, self.min_points)

    def surface(self, particles: np.ndarray) -> float:
        """RMS (m) of the clay's height map minus the goal's over the bins either covers."""
        clay = height_map(particles, self.origin, self.shape)
        covered = (clay > 0) | (self.goal_map > 0)
        return float(np.sqrt(np.mean((clay - self.goal_map)[covered] ** 2))) if covered.any() else 0.0

    def __call__(self, particles: np.ndarray) -> float:
        extra = max(0, self.pieces(particles) - self.goal_pieces)
        d = goal_distance(particles, self.goal, self.seed)
        if self.surface_weight > 0:
            d += self.surface_weight * self.surface(particles)
        return d * (1.0 + TOPOLOGY_WEIGHT * extra)


def point_spacing(points: np.ndarray) -> float:
    """Median nearest-neighbour distance of a cloud (M, 3), metres: its sampling step."""
    from pipeline.geometry.sampling import sampling_step

    return sampling_step(points, 0.5)


def run_interval(points: np.ndarray, point: np.ndarray, rz: float, spacing: float,
                 slab: tuple[float, float] | None = None) -> tuple[float, float] | None:
    """The contiguous run of the solid ``points`` (M, 3) along the closing axis (cos rz, sin rz, 0) through
    ``point``, as (start, end) in metres along the axis from ``point``: points near the axis whose gaps are
    under 1.6 sampling steps (and at least MIN_GAP), widened by half a step at each end for the samples'
    own extent; None when no point lies near ``point``. ``slab`` (half width across the axis, half height),
    m: count the points of that slab about the axis instead of a thin band (what the fingertip plates
    sweep: everything between them is squeezed).

    Unlike grasp_data.local_width, other parts of the shape further along the axis do not count: the
    far bar of an X is not between the fingertips."""
    from pipeline.geometry.runs import axis_run

    # a band wide enough to hold points of an irregular sample (clay particles), gaps a sample can have
    band, gap = max(0.75 * math.sqrt(2.0) * spacing, MIN_BAND), max(1.6 * spacing, MIN_GAP)
    bv, bz = slab if slab is not None else (band, band)
    run = axis_run(points, point, rz, across=bv, height=bz, gap=gap, max_offset=gap)
    return None if run is None else (run[0] - spacing / 2, run[1] + spacing / 2)


def run_width(points: np.ndarray, point: np.ndarray, rz: float, spacing: float,
              slab: tuple[float, float] | None = None) -> float:
    """Width (m) of ``run_interval`` (0 when there is none)."""
    run = run_interval(points, point, rz, spacing, slab)
    return 0.0 if run is None else run[1] - run[0]


def width_height(particles: np.ndarray, centre: np.ndarray) -> float:
    """Height (m) at which to compare widths at ``centre``: its own z, but no higher than half the clay's
    top within half a cell of it in x-y (pressed clay can lie below a grasp's lowest z, and the
    fingertips, reaching down to the table, still close on it)."""
    from pipeline.world.base import CELL_SIZE

    pts = np.asarray(particles, np.float64)
    near = np.hypot(pts[:, 0] - centre[0], pts[:, 1] - centre[1]) < 0.5 * CELL_SIZE
    top = float(pts[near, 2].max()) if near.any() else float(centre[2])
    return float(min(centre[2], 0.5 * top))


def candidate_centres(particles: np.ndarray, goal: np.ndarray, cells=None, max_excess: int = 4) -> list[np.ndarray]:
    """Where to try a grasp: the goal's cell centres that hold clay (the balls the oracle placed) and the
    well-separated clay points lying furthest outside the goal."""
    from scipy.spatial import cKDTree

    from pipeline.world.base import CELL_SIZE, cell_center

    pts = np.asarray(particles, np.float64)
    tree = cKDTree(pts)
    out: list[np.ndarray] = []
    for cell in cells or []:
        c = np.asarray(cell_center(cell), np.float64)
        if tree.query_ball_point(c, 0.5 * CELL_SIZE, return_length=True) > 0:
            out.append(c)
    excess, _ = cKDTree(goal).query(pts)
    added = 0
    for i in np.argsort(-excess):
        if excess[i] <= 1e-4 or added >= max_excess:
            break
        if all(np.linalg.norm(pts[i, :2] - c[:2]) > 0.008 for c in out):
            out.append(pts[i])
            added += 1
    return out


def candidate_grasps(particles: np.ndarray, goal: np.ndarray, n: int, limits: dict,
                     rng: np.random.Generator, cells=None, plate: tuple[float, float] = (0.02, 0.02)) -> list[Grasp]:
    """Up to ``n`` grasps that shape the clay toward the goal, most promising first.

    particles: (P, 3) clay, goal: (G, 3) solid goal cloud, metres; cells: the goal's occupied cells;
    plate: the fingertip plates' (width, height), m. At each centre (``candidate_centres``) and each of
    SHAPING_TURNS closing directions, the clay's and the goal's runs along the closing axis, in the slab
    the plates sweep at the grasp's height, are compared (``run_interval``): where the goal's run is
    narrower and lies within the clay's, the fingertips close on the goal's run, centred on it, to its
    width (the clay is squeezed to it, and flows along the other axes, into the gaps between balls; a
    column's arms are pushed in to the column's width, not each arm to a chord of its edge: a centre
    must lie inside the goal across the closing axis by a quarter of the goal's run, or of its run across
    where that is shorter), and halfway there at half the rank; where it is as wide, a gentle squeeze
    (FLATTEN) at the centre flattens the ball's round flank against the goal's flat face. Candidates are
    ranked by the share of the clay's width that the goal lacks; at each centre the goal's thinnest direction comes first (a sculptor
    thins a bar across it, not along a diagonal), other directions at half weight and less, except a
    squeeze along a bar whose clay runs past the goal's at both ends (it shortens the whole bar: a line
    of balls is longer than its smooth goal), with a little noise to break ties.
    """
    pts = np.asarray(particles, np.float64)
    goal = np.asarray(goal, np.float64)
    sp_clay, sp_goal = point_spacing(pts), point_spacing(goal)
    lo = {k: b[0] for k, b in ACTION_BOUNDS.items()}
    hi = {k: b[1] for k, b in ACTION_BOUNDS.items()}
    z_min = limits.get("z_min") or lo["z"]
    d_max = min(hi["d"], 0.999 * (limits.get("d_max") or hi["d"]))
    slab = (0.5 * plate[0], 0.5 * plate[1])
    scored: list[tuple[float, Grasp]] = []
    for c in candidate_centres(pts, goal, cells):
        x, y = float(np.clip(c[0], lo["x"], hi["x"])), float(np.clip(c[1], lo["y"], hi["y"]))
        z = float(np.clip(width_height(pts, c), z_min + 1e-4, hi["z"]))
        c = np.array([x, y, z])  # where the fingertips close: the runs are of the slab they sweep
        turns = [wrap_rz(-math.pi / 2 + k * math.pi / SHAPING_TURNS) for k in range(SHAPING_TURNS)]
        runs = [(rz, run_interval(pts, c, rz, sp_clay, slab), run_interval(goal, c, rz, sp_goal, slab))
                for rz in turns]
        thinnest = min((g[1] - g[0] for _, cr, g in runs if cr is not None and g is not None), default=0.0)
        for rz, crun, grun in runs:
            if crun is None or grun is None:  # no clay to grasp, or no goal here (a squeeze cannot put it back)
                continue
            cw, gw = crun[1] - crun[0], grun[1] - grun[0]
            if cw <= lo["d"]:
                continue
            u = np.array([math.cos(rz), math.sin(rz)])
            if gw < GOAL_MARGIN * cw:  # squeeze to the goal's run, across its thinnest direction first
                if grun[0] < crun[0] - sp_clay or grun[1] > crun[1] + sp_clay:
                    continue  # the goal's run reaches past the clay's: closing on it would not meet it there
                across = run_interval(goal, c, rz + math.pi / 2, sp_goal)
                inside = None if across is None else min(gw, across[1] - across[0]) / 4
                if across is None or across[0] > -inside or across[1] < inside:
                    continue  # the centre is at the goal's edge: its run there is a chord, not a thin part
                # a squeeze along a bar whose clay runs past the goal at both ends shortens the whole bar:
                # as much a thinning as one across it
                whole = crun[0] < grun[0] - sp_clay and crun[1] > grun[1] + sp_clay and gw > 2 * thinnest
                primary = gw <= 1.02 * thinnest or whole
                shift = 0.5 * (grun[0] + grun[1])
                score = (1.0 - gw / cw) * (1.0 if primary else 0.5 * thinnest / gw)
                options = [(score, gw, shift), (0.5 * score, 0.5 * (gw + cw), shift)]  # and halfway there
            else:
                options = [(0.05 * (1.0 - f), f * cw, 0.0) for f in FLATTEN]
            for score, d, shift in options:
                d = float(np.clip(d, lo["d"], d_max))
                if d >= cw:
                    continue
                gx = float(np.clip(x + shift * u[0], lo["x"], hi["x"]))
                gy = float(np.clip(y + shift * u[1], lo["y"], hi["y"]))
                scored.append((score + rng.uniform(0.0, 1e-3), Grasp(gx, gy, z, rz, d), (x, y)))
    return _round_robin(scored, n)


def _round_robin(scored: list[tuple], n: int) -> list:
    """The ``n`` best of (score, candidate, place) triples, taken in turns across places (best place first,
    then each place's next best), so that the few candidates simulated cover the clay, not one spot."""
    by_place: dict = {}
    seen = set()
    for score, cand, place in sorted(scored, key=lambda t: -t[0]):
        key = tuple(round(v, 5) for v in cand.as_array())
        if key not in seen:  # centres that shift onto one run give the same grasp
            seen.add(key)
            by_place.setdefault(place, []).append(cand)
    out: list = []
    rounds = max((len(v) for v in by_place.values()), default=0)
    for r in range(rounds):
        for cands in by_place.values():
            if r < len(cands) and len(out) < n:
                out.append(cands[r])
    return out


def goal_tops(goal: np.ndarray) -> dict[tuple[int, int], float]:
    """The goal's height map: {(bin x, bin y): highest goal z in that HEIGHT_BIN x-y bin}."""
    g = np.asarray(goal, np.float64)
    keys = np.floor(g[:, :2] / HEIGHT_BIN).astype(int)
    tops: dict[tuple[int, int], float] = {}
    for (i, j), z in zip(map(tuple, keys), g[:, 2]):
        if z > tops.get((i, j), -1.0):
            tops[(i, j)] = float(z)
    return tops


def press_to_goal(particles: np.ndarray, tops: dict, x: float, y: float, rz: float, cfg) -> tuple[Press, float] | None:
    """The press at (x, y) with pads turned by ``rz`` that brings the clay under the pad down to the goal's
    top (the median of the goal's height map ``tops`` over the footprint's clay bins; the highest where
    that is more than PROTECT above the median: a pad that also covers a part the goal wants taller, a
    chair's back beside its seat, must not crush it), and its rank:
    the clay above that height (sum of the particles' excess heights, times the share of those bins the
    goal covers). None where no clay is under the pad, the goal has nothing under it, or nothing stands
    above."""
    from pipeline.world import gripper

    lo = {k: b[0] for k, b in PRESS_BOUNDS.items()}
    hi = {k: b[1] for k, b in PRESS_BOUNDS.items()}
    x, y = float(np.clip(x, lo["x"], hi["x"])), float(np.clip(y, lo["y"], hi["y"]))
    probe = Press(x, y, lo["z"], wrap_rz(rz))
    under = gripper.under_pad(probe, cfg, particles, 0.0)
    if not under.any():
        return None
    bins = {tuple(b) for b in np.floor(particles[under, :2] / HEIGHT_BIN).astype(int)}
    goal_z = [tops[b] for b in bins if b in tops]
    if not goal_z:
        return None
    top = float(np.median(goal_z)) if max(goal_z) - float(np.median(goal_z)) <= PROTECT else max(goal_z)
    z = float(np.clip(top, lo["z"], hi["z"]))
    excess = np.clip(particles[under, 2] - z, 0.0, None)
    if excess.max() < PRESS_EXCESS_MIN:
        return None
    return Press(x, y, z, probe.rz), float(excess.sum()) * len(goal_z) / len(bins)


def seam_centres(cells) -> list[np.ndarray]:
    """The midpoints (3,) m between the centres of neighbouring cells of ``cells`` in one layer (side by side or
    diagonal): where two placed balls meet, the valley a viewer sees between them."""
    from pipeline.world.base import cell_center

    occupied = {tuple(int(v) for v in c) for c in cells or []}
    out, seen = [], set()
    for i, j, k in sorted(occupied):
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            other = (i + di, j + dj, k)
            if other in occupied and ((i, j, k), other) not in seen:
                seen.add(((i, j, k), other))
                out.append(0.5 * (np.asarray(cell_center((i, j, k)), np.float64)
                                  + np.asarray(cell_center(other), np.float64)))
    return out


def candidate_presses(particles: np.ndarray, goal: np.ndarray, tops: dict, n: int, cfg,
                      rng: np.random.Generator, cells=None, seams: bool = False) -> list[Press]:
    """Up to ``n`` presses that bring clay standing above the goal down to the goal's top (``tops``, its
    height map: goal_tops), most promising first, the centres in turns: ``press_to_goal`` at each centre
    (``candidate_centres``, and with ``seams`` the seams between neighbouring cells: ``seam_centres``) and
    PRESS_TURNS pad rotations (the pads' footprint is pipeline.world.gripper.under_pad's of the world config
    ``cfg``)."""
    pts = np.asarray(particles, np.float64)
    scored: list[tuple[float, Press]] = []
    centres = candidate_centres(pts, goal, cells) + (seam_centres(cells) if seams else [])
    for c in centres:
        for k in range(PRESS_TURNS):
            found = press_to_goal(pts, tops, float(c[0]), float(c[1]), -math.pi / 2 + k * math.pi / PRESS_TURNS, cfg)
            if found is not None:
                scored.append((found[1] + rng.uniform(0.0, 1e-9), found[0], (float(c[0]), float(c[1]))))
    return _round_robin(scored, n)


def follow_up_press(particles: np.ndarray, goal_tops_map: dict, grasp: Grasp, cfg) -> Press | None:
    """The press that completes a squeeze: at the grasp's (x, y), the pads' closing axis across the grasp's
    (along the direction the squeezed clay grew), down to the goal's top. A squeeze makes clay narrower and
    taller; pressing it back down sends it further along the bar it is part of (thin, then flatten)."""
    found = press_to_goal(np.asarray(particles, np.float64), goal_tops_map, grasp.x, grasp.y,
                          grasp.rz + math.pi / 2, cfg)
    return found[0] if found is not None else None


def join_passes(particles: np.ndarray, goal: np.ndarray, tops: dict, cells, cfg, limits: dict) -> list[list]:
    """Whole-shape plans that join balls placed on a bar's diagonal (an X's): squeeze every ball of a bar
    across the bar (PASS_SQUEEZE of a cell, the clay flows along it into the gaps to its neighbours), then
    press every column of the plan down to the goal's top (and PASS_DEEPER under it) with the pads along the
    goal's bar there, so the clay spreads along the bar and the seams close; one plan per depth. A greedy
    search of single actions does not find this: each squeeze alone raises the clay (farther from the
    goal) and each press alone leaves the seams a few millimetres open. ``tops``: the goal's height map
    (goal_tops). [] without bars or presses."""
    from pipeline.world.base import cell_center

    lo = {k: b[0] for k, b in ACTION_BOUNDS.items()}
    hi = {k: b[1] for k, b in ACTION_BOUNDS.items()}
    z_min = max(limits.get("z_min") or lo["z"], lo["z"])
    pts = np.asarray(particles, np.float64)
    columns = sorted({(int(c[0]), int(c[1])) for c in cells})
    squeezes, presses = [], {dz: [] for dz in PASS_DEEPER}
    for i, j in columns:
        cx, cy = (float(v) for v in cell_center((i, j, 0))[:2])
        angle, ratio = bar_axis(goal, cx, cy)
        if ratio >= BAR_ELONGATED:
            z = float(np.clip(width_height(pts, np.array([cx, cy, 0.5 * CELL_SIZE])), z_min + 1e-4, hi["z"]))
            d = float(np.clip(PASS_SQUEEZE * CELL_SIZE, lo["d"], hi["d"]))
            squeezes.append(Grasp(float(np.clip(cx, lo["x"], hi["x"])), float(np.clip(cy, lo["y"], hi["y"])), z,
                                  wrap_rz(angle + math.pi / 2), d))
        found = press_to_goal(pts, tops, cx, cy, angle + math.pi / 2, cfg)
        if found is not None:
            press = found[0]
            for dz in PASS_DEEPER:
                presses[dz].append(Press(press.x, press.y, max(press.z - dz, PRESS_BOUNDS["z"][0]), press.rz))
    if not squeezes:
        return []
    return [squeezes + presses[dz] for dz in PASS_DEEPER if presses[dz]]


def _search(world, objective: SearchObjective, candidates, follow_up=None,
            max_actions: int | None = None, tried_plans: list | None = None) -> tuple[list, float, float, int, bool]:
    """Try each candidate (a Grasp or Press, or a whole-shape pass: a list of them, made in order) on a copy
    of ``world``'s state; where ``follow_up(particles, action)`` gives a second action after a grasp, the
    pair too. Returns (best plan: the actions in order, its objective, the current objective, actions
    simulated, whether the best is a pass). Refused or diverging candidates are skipped (in a pass, a
    refused action); plans are compared by the objective they reach; plans of more than ``max_actions``
    (the steps left) are not tried: cut short by the step budget, a squeeze without its press leaves the
    clay taller than it found it. ``tried_plans``: where given, every single action and pair tried is appended
    to it as (objective reached, plan)."""
    from pipeline.common.errors import InputError
    from pipeline.world.actions import execute, record_of

    current = objective(world.particles())
    snap = world.snapshot()
    best, best_d, tried, is_pass = [], current, 0, False
    for candidate in candidates:
        if isinstance(candidate, list):  # a whole-shape plan (join_passes)
            if max_actions is not None and len(candidate) > max_actions:
                continue
            made = []
            for action in candidate:
                try:
                    execute(world, record_of(action))
                except InputError:  # refused before moving (nothing under it): the plan goes on without it
                    continue
                except Exception:  # diverged: the plan is dropped
                    made = []
                    break
                made.append(action)
                tried += 1
            if made:
                dist = objective(world.particles())
                if dist < best_d:
                    best, best_d, is_pass = made, dist, True
            world.restore(snap)
            continue
        action = candidate
        try:
            execute(world, record_of(action))
        except Exception:  # refused or diverged on this candidate: skip it
            world.restore(snap)
            continue
        tried += 1
        dist = objective(world.particles())
        if tried_plans is not None:
            tried_plans.append((dist, [action]))
        if dist < best_d:
            best, best_d, is_pass = [action], dist, False
        pairs = follow_up is not None and isinstance(action, Grasp) and (max_actions is None or max_actions >= 2)
        second = follow_up(world.particles(), action) if pairs else None
        if second is not None:
            try:
                execute(world, record_of(second))
                tried += 1
                dist = objective(world.particles())
                if tried_plans is not None:
                    tried_plans.append((dist, [action, second]))
                if dist < best_d:
                    best, best_d, is_pass = [action, second], dist, False
            except Exception:
                pass
        world.restore(snap)
    return best, best_d, current, tried, is_pass


def lookahead(world, objective: SearchObjective, tried_plans: list, next_candidates, follow_up=None,
              beam: int = 3, max_actions: int | None = None) -> tuple[list, float, int]:
    """A sequence through a worse state: from each of the ``beam`` plans of ``tried_plans`` ((objective, plan)
    of the greedy step, best first) that leave room for more actions, the best plan of the candidates
    ``next_candidates(particles)`` gives there (``_search``). Returns (the best sequence, first plan then
    second, its objective, actions simulated); ([], inf, n) when none could be tried. The world is left at
    the state it was given (snapshot / restore)."""
    from pipeline.world.actions import execute, record_of

    snap = world.snapshot()
    best, best_d, tried = [], math.inf, 0
    seeds = sorted(tried_plans, key=lambda t: t[0])
    taken = 0
    for _, first in seeds:
        if taken >= beam:
            break
        room = None if max_actions is None else max_actions - len(first)
        if room is not None and room < 1:
            continue
        try:
            for action in first:
                execute(world, record_of(action))
        except Exception:  # refused or diverged: not a seed
            world.restore(snap)
            continue
        taken += 1
        second, d, _, n, _ = _search(world, objective, next_candidates(world.particles()), follow_up,
                                     max_actions=room)
        tried += n + len(first)
        if second and d < best_d:
            best, best_d = list(first) + list(second), d
        world.restore(snap)
    return best, best_d, tried


def oracle_cells(cfg: TrialConfig, writer: TrialWriter) -> list:
    """The oracle's plan (written once): one ball per occupied cell of the prior's shape, or of the
    user's goal file's cloud (``cfg.goal_file``), bottom-up."""
    path = writer.root / layout.PLAN_JSON
    if not path.exists():
        if cfg.goal_file:
            from pipeline.prior.base import voxelize

            from .goal import load_goal_file

            occ = voxelize(load_goal_file(cfg.goal_file))
            idx = np.argwhere(occ)
            cells = [[int(v) for v in idx[i]] for i in np.lexsort((idx[:, 1], idx[:, 0], idx[:, 2]))]
            plan = {"prompt": cfg.prompt, "cells": cells, "prior": None,
                    "iterations": [{"role": "oracle", "note": f"explicit goal: the occupancy of {cfg.goal_file}"}]}
        else:
            from pipeline.prior import shape_prior

            prior = shape_prior(cfg.prompt, name=cfg.prior, seed=cfg.seed)
            plan = {"prompt": cfg.prompt, "cells": prior.cells(), "prior": prior.describe(),
                    "iterations": [{"role": "oracle", "note": "explicit goal: the prior's occupancy"}]}
        writer.write_plan(plan)
    return read_json(path)["cells"]


def planned_rest(record: dict) -> list:
    """The actions still to make of the plan a recorded step belongs to (its "then": the records of the
    rest, or, in trials recorded before join passes, the one press that completes a squeeze)."""
    from pipeline.world.actions import from_record

    then = record.get("then")
    if not then:
        return []
    if isinstance(then, dict):
        return [Press(**then)]
    return [from_record(r) for r in then]


def sculpt_oracle(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step=None) -> None:
    """Place the plan's cells, then refine by grasp and press search toward goal.ply (module docstring)."""
    from pipeline.world.actions import record_of
    from pipeline.world.limits import world_limits

    from .goal import trial_goal

    cells = oracle_cells(cfg, writer)
    goal = np.asarray(trial_goal(cfg, writer, cells), np.float64)
    rec = coarse_stage(cfg, writer, timings, cells, on_step)
    world = rec.world
    if cfg.max_refine_steps > 0 and not all(hasattr(world, m) for m in ("snapshot", "restore", "particles")):
        raise TrialFailed(f"the oracle searches on copies of a simulated world; {type(world).__name__} has no "
                          "snapshot/restore/particles (record a person's captures with `sculpt import` instead)")
    limits = world_limits(world)
    objective = (SearchObjective(goal, world.config, cfg.seed, surface_weight=cfg.oracle_surface_weight)
                 if cfg.max_refine_steps > 0 else None)
    tops = goal_tops(goal)
    follow_up = (lambda parts, g: follow_up_press(parts, tops, g, world.config)) if world.can_press else None
    steps = TrialReader(writer.root).steps()
    pending: list = planned_rest(steps[-1].action) if len(steps) > len(cells) else []  # resume: a plan's rest
    pass_made = any(s.action.get("join_pass") for s in steps)

    def decide(it: int, obs) -> Decision:
        nonlocal pass_made
        if pending:  # the rest of a plan chosen at an earlier step (searched then, on that state)
            action = pending.pop(0)
            details = {"planned": "the next action of an earlier step's plan"}
            if pending:
                details["then"] = [record_of(a) for a in pending]
            return Decision("act", action, details)
        plate = (world.config.gripper.plate_width, world.config.gripper.plate_height)

        def singles(parts, rng) -> list:
            out: list = candidate_grasps(parts, goal, cfg.oracle_candidates, limits, rng, cells=cells, plate=plate)
            if world.can_press:
                out += candidate_presses(parts, goal, tops, cfg.oracle_presses, world.config, rng, cells=cells,
                                         seams=cfg.oracle_seam_presses)
            return out

        left = int(cfg.max_refine_steps) - it
        with timings.stage("oracle_search"):
            rng = make_rng(cfg.seed, "oracle-candidates", it)
            parts = world.particles()
            candidates = singles(parts, rng)
            if world.can_press and not pass_made and objective.pieces(parts) > objective.goal_pieces:
                candidates += join_passes(parts, goal, tops, cells, world.config, limits)
            tried_plans: list = []
            plan, best_d, current, tried, is_pass = _search(world, objective, candidates, follow_up,
                                                            max_actions=left, tried_plans=tried_plans)
            sequence = False
            if (not plan or (current - best_d) < cfg.oracle_min_gain * current) and cfg.oracle_beam > 0:
                # no single action (or squeeze and press) helps: look through a worse state, two plans deep
                ahead_rng = make_rng(cfg.seed, "oracle-lookahead", it)
                seq, seq_d, n = lookahead(world, objective, tried_plans, lambda p: singles(p, ahead_rng), follow_up,
                                          beam=int(cfg.oracle_beam), max_actions=left)
                tried += n
                if seq and (current - seq_d) >= cfg.oracle_min_gain * current:
                    plan, best_d, is_pass, sequence = seq, seq_d, False, True
        if not plan or (current - best_d) < cfg.oracle_min_gain * current:
            return Decision("done", reason=f"no candidate of {tried} (sequences of two through the {cfg.oracle_beam} "
                                           f"best first actions included) lowers the search objective "
                                           f"{current:.6f} by {cfg.oracle_min_gain:.1%}")
        details = {"objective_before": current, "objective_expected": best_d, "actions_simulated": tried}
        if sequence:
            details["lookahead"] = len(plan)
        if is_pass:
            details["join_pass"] = len(plan)
            pass_made = True
        if len(plan) > 1:
            pending.extend(plan[1:])
            details["then"] = [record_of(a) for a in plan[1:]]
        return Decision("act", plan[0], details)

    refine_stage(cfg, writer, rec, decide, on_step)
