"""Small synthetic trial directories and scores.json files for tests and benchmarks (not a simulator).

Each step's cloud is a seeded ellipsoid of clay that grows taller step by step; its images are the
points splatted orthographically (z up) onto a white canvas. Written with the project's TrialWriter,
so the layout is exactly the one real trials have.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.common.seeding import make_rng
from pipeline.trial import TrialWriter


def ellipsoid(n: int, radii: tuple[float, float, float], rng: np.random.Generator) -> np.ndarray:
    """(n, 3) float32 points on an ellipsoid surface resting on the table (z >= 0), metres."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    pts = v * np.asarray(radii)
    pts[:, 2] += radii[2]
    return pts.astype(np.float32)


def splat(points: np.ndarray, px: int, camera: str = "iso") -> np.ndarray:
    """(px, px, 3) uint8 image of (N, 3) points: 'top' looks down z, 'iso' from (1, -1, 1)."""
    p = np.asarray(points, dtype=np.float64)
    if camera == "top":
        u, v, depth = p[:, 0], p[:, 1], -p[:, 2]
    else:
        right = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
        fwd = -np.array([1.0, -1.0, 1.0]) / np.sqrt(3)
        up = np.cross(right, fwd)
        u, v, depth = p @ right, p @ up, p @ fwd
    scale = 0.06
    col = np.clip(((u / scale + 1) / 2 * px).astype(int), 0, px - 1)
    row = np.clip(((1 - v / scale) / 2 * px).astype(int), 0, px - 1)
    img = np.full((px, px, 3), 255, dtype=np.uint8)
    shade = np.clip(120 + 900 * (depth - depth.min()), 0, 230).astype(np.uint8)
    order = np.argsort(-depth)  # far first, near last (painter's order)
    for dr in (0, 1):
        for dc in (0, 1):
            r, c = np.clip(row[order] + dr, 0, px - 1), np.clip(col[order] + dc, 0, px - 1)
            img[r, c, 0] = shade[order]
            img[r, c, 1] = (shade[order] * 0.8).astype(np.uint8)
            img[r, c, 2] = (shade[order] * 0.6).astype(np.uint8)
    return img


def clusters_of(points: np.ndarray, rng: np.random.Generator, k: int = 10) -> dict[str, np.ndarray]:
    """'clusters_llm' (10, 50, 3), 'clusters' (10, 256, 3): z-sorted slabs resampled; 'clay': all points."""
    order = np.argsort(points[:, 2], kind="stable")
    slabs = np.array_split(points[order], k)
    small = np.stack([s[rng.choice(len(s), 50, replace=len(s) < 50)] for s in slabs])
    big = np.stack([s[rng.choice(len(s), 256, replace=len(s) < 256)] for s in slabs])
    return {"clusters_llm": small.astype(np.float32), "clusters": big.astype(np.float32),
            "clay": points.astype(np.float32)}


def make_synthetic_trial(root: str | Path, *, shape: str = "column", steps: int = 4, points: int = 2000,
                         seed: int = 0, source: str = "pipeline", pxs: tuple[int, ...] = (224,),
                         cameras: tuple[str, ...] = ("iso", "top"), clusters: bool = True,
                         goal: bool = False) -> Path:
    """Write a finished trial with ``steps`` steps and final/ into ``root``; returns root."""
    rng = make_rng(seed, "synthetic-trial")
    w = TrialWriter.create(root, prompt=shape, seed=seed, config={"synthetic": True, "steps": steps},
                           source=source, shape=shape)
    cloud = None
    for i in range(steps):
        height = 0.01 + 0.01 * i
        cloud = ellipsoid(points, (0.02, 0.02, height), rng)
        w.write_step(i, action={"kind": "synthetic", "height": height}, cloud=cloud,
                     clusters=clusters_of(cloud, rng) if clusters else None,
                     images={(c, p): splat(cloud, p, c) for c in cameras for p in pxs})
    if cloud is None:
        cloud = ellipsoid(points, (0.02, 0.02, 0.01), rng)
    w.write_final(cloud=cloud, images={(c, p): splat(cloud, p, c) for c in cameras for p in pxs})
    if goal:
        from pipeline.common.io import read_json, write_json, write_ply

        write_ply(Path(root) / "goal.ply", ellipsoid(points, (0.02, 0.02, 0.05), rng))
        meta = read_json(Path(root) / "trial.json")
        write_json(Path(root) / "trial.json", {**meta, "goal": "goal.ply"})
    w.set_status("done")
    return Path(root)


# --- scores.json per the evaluation schema, without scoring anything (report tests and benchmarks) ---
SCORE_TEMPLATES = ("a {shape} shape in clay", "{shape}")


def scores_json(trial: str, shape: str, source: str, seed: int, clip: float, llm: int, *, n_steps: int = 6,
                slope: float = 0.002) -> dict:
    """A scores.json per the evaluation schema, with CLIP/PointCLIP trajectories rising by ``slope``."""
    rng = np.random.default_rng(seed)

    def block(base):
        steps = [{"step": i, "scores": {t: float(base + slope * i + rng.normal(0, 0.001)) for t in SCORE_TEMPLATES}}
                 for i in range(n_steps)]
        steps.append({"step": "final", "scores": dict(steps[-1]["scores"])})
        return {"available": True, "reason": None, "model": "ViT-B-32", "pretrained": "random-test",
                "camera": "iso", "templates": list(SCORE_TEMPLATES), "steps": steps}

    return {"trial": trial, "prompt": f"a {shape}", "shape": shape, "source": source, "seed": seed,
            "summary": {"clip": clip, "pointclip": None, "llm": llm, "cd": 0.01, "emd": None, "hd": None,
                        "iou": None},
            "clip": block(clip - slope * n_steps), "pointclip": block(0.1),
            "fits": [], "llm_rating": {"available": True, "backend": "fake", "rating": llm, "reason": None,
                                       "attempts": 1},
            "geometry": None, "config": {}, "versions": {}, "scored_at": "2026-01-01T00:00:00+00:00"}
