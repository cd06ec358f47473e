"""The action model's synthetic pretraining set (Point Cloud Action Model): pairs of a cluster and a
randomly modified copy of it, labelled with CD and EMD (``distances``)."""

from __future__ import annotations

import numpy as np

from .distances import chamfer, emd
from .modify import MODIFICATIONS, Modification, apply_modification

WEIGHT_RANGE = (0.1, 1.0)  # weights of the random modifications, uniform in this range


def random_modification(rng: np.random.Generator, cluster: int = 0,
                        weight_range: tuple[float, float] = WEIGHT_RANGE) -> Modification:
    """A random Modification of ``cluster`` in the paper's form (``volume="paper"``, as Table 1 draws them): function uniform over the registry; lengthen/shorten get a
    uniform random 3D unit direction, thin a random horizontal one, flatten (0, 0, -1); weight uniform
    in ``weight_range``."""
    names = MODIFICATIONS.names()
    function = names[int(rng.integers(len(names)))]
    if function == "flatten":
        direction = np.array([0.0, 0.0, -1.0])
    elif function == "thin":
        t = rng.uniform(0, 2 * np.pi)
        direction = np.array([np.cos(t), np.sin(t), 0.0])
    else:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
    weight = float(rng.uniform(*weight_range))
    return Modification(cluster=int(cluster), function=function,
                        direction=tuple(float(v) for v in direction), weight=weight, volume="paper")


def make_modification_pairs(clouds, n_pairs: int, rng: np.random.Generator, *, max_pre_steps: int = 2,
                            weight_range: tuple[float, float] = WEIGHT_RANGE
                            ) -> tuple[np.ndarray, np.ndarray, list[Modification]]:
    """Synthetic (state, next state) pairs from source clusters, as the paper's pretraining set.

    clouds: (S, P, 3) metres, the source clusters (e.g. perceived clusters of a few captures).
    For each pair a source s is drawn uniformly; the state is clouds[s] after 0..max_pre_steps random
    modifications (the paper samples the functions "iteratively"), and the next state is the state after
    one more random modification. Returns states (n_pairs, P, 3) float32, next_states (n_pairs, P, 3)
    float32, and the n_pairs last modifications, whose ``cluster`` is the source index s.
    """
    src = np.asarray(clouds, dtype=np.float64)
    if src.ndim != 3 or src.shape[2] != 3 or src.shape[0] < 1:
        raise ValueError(f"clouds must be (S, P, 3) with S >= 1, got shape {src.shape}")
    if n_pairs < 1:
        raise ValueError(f"n_pairs must be at least 1, got {n_pairs}")
    states = np.empty((n_pairs,) + src.shape[1:], dtype=np.float32)
    nexts = np.empty_like(states)
    mods: list[Modification] = []
    for i in range(n_pairs):
        s = int(rng.integers(len(src)))
        state = src[s][None]
        for _ in range(int(rng.integers(max_pre_steps + 1))):
            state = apply_modification(state, random_modification(rng, 0, weight_range))
        mod = random_modification(rng, 0, weight_range)
        nxt = apply_modification(state, mod)
        states[i], nexts[i] = state[0], nxt[0]
        mods.append(Modification(cluster=s, function=mod.function, direction=mod.direction, weight=mod.weight,
                                 volume=mod.volume))
    return states, nexts, mods


def label_pairs(states, next_states) -> tuple[np.ndarray, np.ndarray]:
    """CD and EMD (``distances.chamfer`` / ``distances.emd``, exact for equal sizes) of each pair.

    states, next_states: (P, N, 3) metres. Returns cd (P,) float64, emd (P,) float64, metres.
    """
    a = np.asarray(states)
    b = np.asarray(next_states)
    if a.ndim != 3 or a.shape[2] != 3 or a.shape != b.shape:
        raise ValueError(f"states and next_states must both be (P, N, 3), got {a.shape} and {b.shape}")
    cd = np.array([chamfer(x, y) for x, y in zip(a, b)], dtype=np.float64)
    em = np.array([emd(x, y) for x, y in zip(a, b)], dtype=np.float64)
    return cd, em
