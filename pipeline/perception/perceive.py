"""Perception (paper, Perception): capture -> isolated clay -> 10 ordered regional clusters of 256 points
(and 50 for the LLM's text view).

Steps: crop to the workspace box, colour threshold, statistical outlier removal, seeded k-means on xyz
(k-means++ init; the paper's "k-nearest-neighbours" clustering into regional patches), DESIGN.md's
cluster order, then farthest point sampling of each cluster to exactly 256 points.

Stability across steps: with ``previous`` the k-means also runs one Lloyd refinement from the
previous step's (ordered) centroids, and that warm start is kept unless its inertia is more than
``warm_start_slack`` (10%) above the best fresh k-means++ restart (the clay changed too much, e.g.
many balls added: the fresh clustering is used and ``from_previous`` matches regions by centroid
distance instead). The warm start makes the partition follow the same regions (tested: >= 90% of the
clay keeps its region across a small deformation; 70-85% was measured with fresh restarts alone).

The order rule is then applied to the new centroids as always: the rule wins, cluster 0 is always
the bottom. A region therefore keeps its index unless its centroid moved past another one in the
(z, x, y) order. Clusters of one flat layer have centroid heights within about 1 mm of each other,
so which of them rounds to the lower millimetre (and comes first) can flip with sensor noise: their
indices may permute between steps although the regions did not change. ``Perceived.from_previous``
records the correspondence: region ``i`` of the previous step is region ``from_previous[i]`` now.
Use it to follow a region (e.g. the cluster a sub-goal modified) across a grasp.

Documented accuracy on the simulator's captures (``pipeline.world.observe.capture``, tested in
tests/pipeline/perception/test_perception_capture.py): every perceived clay point lies within 5 mm of a particle (mean
under 2 mm: the rendered surface is a smoothed mesh around the particles), no table or background
point survives, and CD(clay, particles) < 6 mm; most of that CD is the interior and underside of the
clay, which no camera sees.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from pipeline.common.errors import InputError
from pipeline.common.io import read_ply
from pipeline.common.seeding import make_rng
from pipeline.geometry.sampling import resample_to
from pipeline.world.base import Capture

from .cluster import cluster_order, kmeans
from .config import PerceptionConfig
from .segment import color_mask, crop_mask, statistical_outlier_mask


@dataclass
class Perceived:
    """What perception makes of one capture (K = config.n_clusters, P = 256, L = 50, M clay points).

    clay (M, 3) float32 metres: the isolated clay points; colors (M, 3) float32 in [0, 1];
    labels (M,) int64: cluster index of each clay point (in the ordered numbering);
    centroids (K, 3) float32: mean of each cluster's clay points, in cluster order;
    clusters (K, P, 3) float32: each cluster resampled to exactly P points (farthest point sampling;
    a cluster with fewer than P members lists all of them, then jittered copies: see resample_to);
    clusters_llm (K, L, 3) float32: the first L of those (their farthest-point prefix);
    from_previous (K,) int64 or None: with ``previous``, the index now of each previous cluster's region.
    """

    clay: np.ndarray
    colors: np.ndarray
    labels: np.ndarray
    centroids: np.ndarray
    clusters: np.ndarray
    clusters_llm: np.ndarray
    from_previous: np.ndarray | None = None

    def to_npz_dict(self) -> dict[str, np.ndarray]:
        """Arrays for a trial step's clusters.npz: clusters, clusters_llm, centroids, clay, labels
        (and from_previous when this step was warm-started from the previous one)."""
        out = {"clusters": self.clusters, "clusters_llm": self.clusters_llm, "centroids": self.centroids,
               "clay": self.clay, "labels": self.labels}
        if self.from_previous is not None:
            out["from_previous"] = self.from_previous
        return out

    @classmethod
    def from_npz_dict(cls, d) -> "Perceived":
        """Rebuild from a clusters.npz mapping (colours are not stored there; they come back as zeros)."""
        clay = np.asarray(d["clay"], dtype=np.float32)
        return cls(clay=clay, colors=np.zeros_like(clay), labels=np.asarray(d["labels"], dtype=np.int64),
                   centroids=np.asarray(d["centroids"], dtype=np.float32),
                   clusters=np.asarray(d["clusters"], dtype=np.float32),
                   clusters_llm=np.asarray(d["clusters_llm"], dtype=np.float32),
                   from_previous=np.asarray(d["from_previous"], dtype=np.int64) if "from_previous" in d else None)


def isolate_clay(capture: Capture, config: PerceptionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Crop, colour-threshold and outlier-filter a capture: (clay (M, 3) float32, colours (M, 3) float32)."""
    pts, cols = capture.points, capture.colors
    keep = crop_mask(pts, config.bounds_min, config.bounds_max) & np.isfinite(pts).all(1)
    keep &= color_mask(cols, config)
    pts, cols = pts[keep], cols[keep]
    if config.outlier_neighbors > 1 and len(pts) > config.outlier_neighbors:
        inl = statistical_outlier_mask(pts.astype(np.float64), config.outlier_neighbors, config.outlier_std_ratio)
        pts, cols = pts[inl], cols[inl]
    return pts.astype(np.float32), cols.astype(np.float32)


def _inertia(points: np.ndarray, centres: np.ndarray, labels: np.ndarray) -> float:
    return float(((points.astype(np.float64) - centres[labels]) ** 2).sum())


def _previous_centroids(previous, k: int) -> np.ndarray | None:
    if previous is None:
        return None
    c = previous.centroids if isinstance(previous, Perceived) else previous
    c = np.asarray(c, dtype=np.float64)
    if c.shape != (k, 3):
        raise InputError(f"previous centroids must be ({k}, 3)", field="previous", value=c.shape)
    return c


def perceive(capture: Capture, *, seed: int = 0, config: PerceptionConfig | None = None,
             previous: "Perceived | np.ndarray | None" = None) -> Perceived:
    """Isolate, cluster and resample the clay of ``capture`` (points (N, 3) metres, colours (N, 3)).

    Deterministic for ``seed``. ``previous``: the previous step's Perceived (or its (K, 3) centroids) to
    warm-start the clustering (see the module docstring for how this interacts with the order rule).
    Raises InputError when fewer than max(min_clay_points, n_clusters) clay points remain.
    """
    cfg = config or PerceptionConfig()
    k = int(cfg.n_clusters)
    if k < 1 or cfg.points_per_cluster < 1 or not 1 <= cfg.llm_points <= cfg.points_per_cluster:
        raise InputError("need n_clusters >= 1 and 1 <= llm_points <= points_per_cluster", field="n_clusters",
                         value=(cfg.n_clusters, cfg.points_per_cluster, cfg.llm_points))
    clay, colors = isolate_clay(capture, cfg)
    need = max(int(cfg.min_clay_points), k)
    if len(clay) < need:
        raise InputError(f"only {len(clay)} clay points left after the workspace crop, colour rule "
                         f"'{cfg.color_rule}' and outlier removal (need at least {need}); check the capture "
                         f"and PerceptionConfig bounds/colour settings", field="capture")
    n_distinct = len(np.unique(clay, axis=0))
    if n_distinct < k:
        raise InputError(f"the clay has only {n_distinct} distinct points, fewer than n_clusters={k}",
                         field="capture")
    rng = make_rng(seed, "perception")
    init = _previous_centroids(previous, k)
    centres, raw_labels = kmeans(clay, k, rng, n_init=cfg.kmeans_n_init, max_iter=cfg.kmeans_max_iter)
    warm = False
    if init is not None:
        w_centres, w_labels = kmeans(clay, k, rng, init=init, max_iter=cfg.kmeans_max_iter)
        if _inertia(clay, w_centres, w_labels) <= (1 + cfg.warm_start_slack) * _inertia(clay, centres, raw_labels):
            centres, raw_labels, warm = w_centres, w_labels, True
    order = cluster_order(centres)
    rank = np.empty(k, dtype=np.int64)
    rank[order] = np.arange(k)
    labels = rank[raw_labels]
    centroids = centres[order]
    from_previous = None
    if init is not None:
        # warm start: raw cluster i grew from previous cluster i. Fresh: match centroids one-to-one.
        from_previous = rank.copy() if warm else linear_sum_assignment(cdist(init, centroids))[1].astype(np.int64)
    clusters = np.stack([resample_to(clay[labels == i], cfg.points_per_cluster, rng, jitter=cfg.pad_jitter)
                         for i in range(k)])
    return Perceived(clay=clay, colors=colors, labels=labels, centroids=centroids.astype(np.float32),
                     clusters=clusters, clusters_llm=np.ascontiguousarray(clusters[:, : cfg.llm_points]),
                     from_previous=from_previous)


def read_capture(path: str | Path) -> Capture:
    """A capture from a .ply (pipeline.common.io.read_ply) or .pcd (Open3D) file.

    A file without colours gets NaN colours, which only the colour rule 'none' accepts.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("capture file not found", file=str(path))
    suffix = path.suffix.lower()
    if suffix == ".ply":
        pts, cols = read_ply(path)
    elif suffix == ".pcd":
        import open3d as o3d

        pcd = o3d.io.read_point_cloud(str(path), format="pcd")
        pts = np.asarray(pcd.points, dtype=np.float32)
        if len(pts) == 0:
            raise InputError("no points could be read (empty or not a PCD file)", file=str(path))
        cols = np.asarray(pcd.colors, dtype=np.float32) if pcd.has_colors() else None
    else:
        raise InputError(f"unsupported capture format '{suffix}' (use .ply or .pcd)", file=str(path))
    if cols is None:
        cols = np.full_like(pts, np.nan)
    return Capture(points=pts, colors=cols)


def perceive_file(path: str | Path, *, seed: int = 0, config: PerceptionConfig | None = None,
                  previous: "Perceived | np.ndarray | None" = None) -> Perceived:
    """``perceive`` of a real or recorded capture file (.ply or .pcd), through the same steps."""
    capture = read_capture(path)
    cfg = config or PerceptionConfig()
    if np.isnan(capture.colors).any() and cfg.color_rule != "none":
        raise InputError(f"the capture has no colours, so colour rule '{cfg.color_rule}' cannot apply "
                         "(use color_rule='none' for an already segmented cloud)", file=str(path))
    return perceive(capture, seed=seed, config=cfg, previous=previous)
