"""The paper's point-cloud modification API (LLM-Based Sub-Goal Generation): lengthen, shorten,
flatten, thin. Each acts on one cluster (P, 3), metres, takes a weight in [0, 1], and returns a new
array (the input is never modified).

Factors (``s`` is the scale applied to offsets from the cluster centroid, w the weight):
- lengthen: along the unit direction u, s = 1 + GROW * w   (w = 1 doubles the extent along u)
- shorten:  along the unit direction u, s = 1 - SHRINK * w (w = 1 halves it)
- thin:     along the horizontal unit vector perpendicular to the x-y part of the direction,
            s = 1 - SHRINK * w (the extent along the direction itself and along z is kept)
- flatten:  z' = z_min + (1 - SHRINK * w) * (z - z_min) with z_min the cluster's lowest z, so the top
            comes down, no point goes below z_min, and x, y are kept; ``direction`` is accepted for a
            uniform call signature and ignored.
w = 0 is the identity for every function. The components of the offset orthogonal to the acted-on
axis are untouched, so the centroid (and for flatten the floor) stays where it was.

Those are the paper's forms (``volume="paper"``). A ``Modification`` keeps the modified clay's volume by
default (``volume="kept"``, DESIGN.md "Sub-goals": clay keeps its volume, so a sub-goal that adds volume is
one no action reaches): the acted-on axis is scaled by s as above and the two axes orthogonal to it by
1/sqrt(s) about the centroid (``keep_volume``), and the body is set back on its lowest z, so it rests where
it rested (flatten: heights by s above the floor, x and y by 1/sqrt(s); thin: the horizontal width by s,
length and height by 1/sqrt(s)). A modification's ``cluster`` is one index or a list of them (a layer, a
bar, the whole shape): the union of those clusters is modified as one body about its own centroid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.registry import Registry

from ._checks import as_clusters, as_cloud

GROW = 1.0  # lengthen scales offsets along the direction by 1 + GROW * weight
SHRINK = 0.5  # shorten/thin/flatten scale by 1 - SHRINK * weight

ModFn = Callable[[np.ndarray, Sequence[float], float], np.ndarray]
MODIFICATIONS: Registry[ModFn] = Registry("modification function")
DESCRIPTIONS: dict[str, str] = {}


def _register(name: str, description: str):
    def deco(fn: ModFn) -> ModFn:
        MODIFICATIONS.register(name)(fn)
        DESCRIPTIONS[name] = description
        return fn
    return deco


# --- validation ------------------------------------------------------------------------------------

def check_weight(weight) -> float:
    """The weight as a float in [0, 1]; InputError naming field 'weight' otherwise."""
    try:
        w = float(weight)
    except (TypeError, ValueError):
        raise InputError("weight must be a number in [0, 1]", field="weight", value=weight) from None
    if not (math.isfinite(w) and 0.0 <= w <= 1.0):
        raise InputError(f"weight {w!r} is outside [0, 1]", field="weight")
    return w


def check_direction(direction, *, horizontal: bool = False, allow_zero: bool = False) -> np.ndarray:
    """The direction (3 numbers) as a unit (3,) float64 vector; InputError naming 'direction' otherwise.

    With ``horizontal`` only its x-y part is kept (z set to 0) and that part must be non-zero. With
    ``allow_zero`` (flatten, which ignores the direction) a zero vector is returned as it is.
    """
    try:
        d = np.asarray(direction, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError("direction must be three numbers (dx, dy, dz)", field="direction", value=direction) from None
    if d.shape != (3,):
        raise InputError("direction must be three numbers (dx, dy, dz)", field="direction",
                         value=list(np.ravel(direction)))
    if not np.isfinite(d).all():
        raise InputError("direction has a non-finite component", field="direction", value=d.tolist())
    if horizontal:
        d = np.array([d[0], d[1], 0.0])
    norm = float(np.linalg.norm(d))
    if allow_zero and norm < 1e-12:
        return d
    if norm < 1e-12:
        what = "x-y part of the direction" if horizontal else "direction"
        raise InputError(f"the {what} is zero", field="direction", value=np.asarray(direction, dtype=float).tolist())
    return d / norm


def _scale_along(cloud, axis: np.ndarray, factor: float) -> np.ndarray:
    p = as_cloud(cloud, "cloud")
    out_dtype = np.asarray(cloud).dtype if np.issubdtype(np.asarray(cloud).dtype, np.floating) else np.float64
    c = p.mean(0)
    t = (p - c) @ axis
    out = p + ((factor - 1.0) * t)[:, None] * axis[None, :]
    return out.astype(out_dtype)


# --- the four functions ----------------------------------------------------------------------------

def lengthen(cloud, direction, weight) -> np.ndarray:
    """Stretch ``cloud`` (P, 3) along ``direction`` about its centroid by 1 + GROW * weight: new (P, 3)."""
    return _scale_along(cloud, check_direction(direction), 1.0 + GROW * check_weight(weight))


def shorten(cloud, direction, weight) -> np.ndarray:
    """Compress ``cloud`` (P, 3) along ``direction`` about its centroid by 1 - SHRINK * weight: new (P, 3)."""
    return _scale_along(cloud, check_direction(direction), 1.0 - SHRINK * check_weight(weight))


def thin(cloud, direction, weight) -> np.ndarray:
    """Compress ``cloud`` (P, 3) perpendicular to the x-y ``direction``, in the horizontal plane, by
    1 - SHRINK * weight about its centroid: new (P, 3)."""
    d = check_direction(direction, horizontal=True)
    perp = np.array([-d[1], d[0], 0.0])
    return _scale_along(cloud, perp, 1.0 - SHRINK * check_weight(weight))


def flatten(cloud, weight, direction=None) -> np.ndarray:
    """Lower the z of ``cloud`` (P, 3) toward its lowest z: z' = z_min + (1 - SHRINK * weight)(z - z_min).

    New (P, 3); x, y unchanged; no point goes below z_min. ``direction`` is ignored (uniform signature).
    """
    w = check_weight(weight)
    p = as_cloud(cloud, "cloud")
    out_dtype = np.asarray(cloud).dtype if np.issubdtype(np.asarray(cloud).dtype, np.floating) else np.float64
    out = p.copy()
    z0 = p[:, 2].min()
    out[:, 2] = z0 + (1.0 - SHRINK * w) * (p[:, 2] - z0)
    out[:, 2] = np.maximum(out[:, 2], z0)
    return out.astype(out_dtype)


_register("lengthen", "increase the spacing between points along the direction; the space added is "
          "proportional to the weight (weight 1 doubles the length along it)")(lengthen)
_register("shorten", "reduce the spacing between points along the direction; the space removed is "
          "proportional to the weight (weight 1 halves the length along it)")(shorten)
_register("flatten", "reduce the z-values of the points proportionally to the weight, never below the "
          "cluster's lowest z (weight 1 halves the height); the direction is ignored")(
    lambda cloud, direction, weight: flatten(cloud, weight, direction))
_register("thin", "reduce the spacing between points perpendicular to the x,y direction, in the "
          "horizontal plane; the space removed is proportional to the weight (weight 1 halves the width)")(thin)


def describe_functions() -> str:
    """One line per modification function, ``name: description``, for the sub-goal prompt."""
    return "\n".join(f"- '{name}': {DESCRIPTIONS[name]}" for name in MODIFICATIONS.names())


# --- the volume-kept forms ------------------------------------------------------------------------

VOLUME_FORMS = ("kept", "paper")  # Modification.volume: the clay's volume kept (default), or the paper's form
DEFAULT_VOLUME = "kept"
RECORD_VOLUME = "paper"  # the form of a recorded modification that names none (written before the field)


def acted_axis(function: str, direction) -> np.ndarray:
    """The unit axis (3,) a modification scales by its factor: the direction for lengthen and shorten, the
    horizontal perpendicular of its x-y part for thin, +z for flatten."""
    if function == "flatten":
        return np.array([0.0, 0.0, 1.0])
    if function == "thin":
        d = check_direction(direction, horizontal=True)
        return np.array([-d[1], d[0], 0.0])
    return check_direction(direction)


def factor(function: str, weight: float) -> float:
    """The scale a modification applies along its acted-on axis (module docstring)."""
    w = check_weight(weight)
    return 1.0 + GROW * w if function == "lengthen" else 1.0 - SHRINK * w


def keep_volume(cloud, function: str, direction, weight) -> np.ndarray:
    """``function`` of ``cloud`` (P, 3) with the clay's volume kept: offsets from the centroid scaled by s
    along the acted-on axis (``acted_axis``) and by 1/sqrt(s) along the two axes orthogonal to it, then the
    body shifted back onto its lowest z (it rests where it rested); a new (P, 3) array."""
    if function not in MODIFICATIONS:
        raise InputError(f"unknown modification function '{function}'", field="function", value=function)
    p = as_cloud(cloud, "cloud")
    out_dtype = np.asarray(cloud).dtype if np.issubdtype(np.asarray(cloud).dtype, np.floating) else np.float64
    s = factor(function, weight)
    a = acted_axis(function, direction)
    c = p.mean(0)
    off = p - c
    t = off @ a
    rest = off - np.outer(t, a)
    out = c + np.outer(s * t, a) + rest / math.sqrt(s)
    out[:, 2] += p[:, 2].min() - out[:, 2].min()
    return out.astype(out_dtype)


def check_volume(volume) -> str:
    """``volume`` as one of VOLUME_FORMS; InputError naming field 'volume' otherwise."""
    if volume not in VOLUME_FORMS:
        raise InputError(f"volume must be one of {', '.join(VOLUME_FORMS)}", field="volume", value=volume)
    return volume


# --- a modification of one cluster, or of several as one body, of a stack --------------------------

def _indices(cluster) -> tuple[int, ...]:
    if isinstance(cluster, (list, tuple, np.ndarray)):
        return tuple(cluster)
    return (cluster,)


@dataclass(frozen=True)
class Modification:
    """One sub-goal edit: apply ``function`` to cluster ``cluster`` of a (K, P, 3) stack, or to the union of
    the clusters ``cluster`` lists (a tuple of indices: a layer, a bar, the whole shape), modified as one body.

    ``direction``: (dx, dy, dz), any non-zero length (normalised when applied; thin uses its x-y
    part; flatten ignores it, so there it may be zero or omitted). ``weight``: in [0, 1], how strong the edit
    is. ``volume``: 'kept' (default: the clay's volume kept, ``keep_volume``) or 'paper' (the paper's form,
    one axis alone).
    """

    cluster: int | tuple[int, ...]
    function: str
    direction: tuple[float, float, float]
    weight: float
    volume: str = DEFAULT_VOLUME

    FIELDS = ("cluster", "function", "direction", "weight", "volume")
    REQUIRED = ("cluster", "function", "direction", "weight")

    @property
    def indices(self) -> tuple[int, ...]:
        """The modified clusters' indices, in the order given (one for a single cluster)."""
        return tuple(int(c) for c in _indices(self.cluster))

    @property
    def first(self) -> int:
        """The first modified cluster: where a single-cluster consumer (an action model) reads the region."""
        return self.indices[0]

    def validate(self, n_clusters: int | None = None) -> "Modification":
        """Raise InputError naming the field for an unknown function, a cluster outside 0..n_clusters-1 (or an
        empty or repeating list of them), a weight outside [0, 1], a zero / non-finite direction or an unknown
        volume form; returns self."""
        if self.function not in MODIFICATIONS:
            raise InputError(f"unknown modification function '{self.function}'. "
                             f"Available: {', '.join(MODIFICATIONS.names())}", field="function")
        items = _indices(self.cluster)
        if not items:
            raise InputError("the cluster list is empty", field="cluster", value=list(items))
        hi = f"{n_clusters - 1}" if n_clusters is not None else "K-1"
        for c in items:
            if isinstance(c, bool) or not isinstance(c, (int, np.integer)):
                raise InputError("cluster must be an integer index or a list of them", field="cluster",
                                 value=self.cluster if not isinstance(self.cluster, tuple) else list(self.cluster))
            if c < 0 or (n_clusters is not None and c >= n_clusters):
                raise InputError(f"cluster {c} is outside 0..{hi}", field="cluster")
        if len(set(int(c) for c in items)) != len(items):
            raise InputError("the cluster list repeats an index", field="cluster", value=[int(c) for c in items])
        check_weight(self.weight)
        check_direction(self.direction, horizontal=self.function == "thin", allow_zero=self.function == "flatten")
        check_volume(self.volume)
        return self

    @classmethod
    def from_dict(cls, d: dict, *, n_clusters: int | None = None, volume: str = DEFAULT_VOLUME) -> "Modification":
        """Build and validate from ``{"cluster", "function", "direction", "weight"[, "volume"]}`` (locked keys;
        ``direction`` may be omitted for flatten, meaning (0, 0, -1); ``cluster`` an index or a list of them;
        ``volume`` absent: the given default)."""
        if not isinstance(d, dict):
            raise InputError("a modification is an object with cluster, function, direction, weight", value=d)
        unknown = sorted(set(d) - set(cls.FIELDS))
        if unknown:
            raise InputError(f"unknown key(s) {', '.join(unknown)} in a modification. Valid: {', '.join(cls.FIELDS)}",
                             field=unknown[0])
        for key in cls.REQUIRED:
            if key not in d and not (key == "direction" and d.get("function") == "flatten"):
                raise InputError("missing in a modification", field=key)
        function = d["function"]
        if not isinstance(function, str):
            raise InputError("function must be a name", field="function", value=function)
        cluster = d["cluster"]
        if isinstance(cluster, (list, tuple)):
            cluster = tuple(int(c) if isinstance(c, float) and c.is_integer() else c for c in cluster)
            if len(cluster) == 1:
                cluster = cluster[0]
        elif isinstance(cluster, float) and cluster.is_integer():
            cluster = int(cluster)
        direction = d.get("direction", (0.0, 0.0, -1.0))
        check_direction(direction, allow_zero=True)  # rejects non-numbers before the tuple() below
        mod = cls(cluster=cluster, function=function,
                  direction=tuple(float(v) for v in np.asarray(direction, dtype=float).reshape(3)),
                  weight=check_weight(d["weight"]), volume=check_volume(d.get("volume", volume)))
        return mod.validate(n_clusters)

    @classmethod
    def from_record(cls, d: dict, *, n_clusters: int | None = None) -> "Modification":
        """``from_dict`` of a recorded modification (an action.json's): one that names no ``volume`` was made
        before the field existed, in the paper's form (RECORD_VOLUME)."""
        return cls.from_dict(d, n_clusters=n_clusters, volume=RECORD_VOLUME)

    def to_dict(self) -> dict:
        idx = self.indices
        return {"cluster": idx[0] if len(idx) == 1 and not isinstance(self.cluster, tuple) else list(idx),
                "function": self.function, "direction": [float(v) for v in self.direction],
                "weight": float(self.weight), "volume": self.volume}

    def apply_to_cloud(self, cloud) -> np.ndarray:
        """The modified copy of one body (P, 3): the paper's function, or its volume-kept form."""
        self.validate()
        if self.volume == "kept":
            return keep_volume(cloud, self.function, self.direction, self.weight)
        return MODIFICATIONS.get(self.function)(cloud, self.direction, self.weight)

    def region(self, clusters) -> np.ndarray:
        """The union (sum of P_i, 3) of the modified clusters of ``clusters`` (K, P, 3), in index order."""
        arr = as_clusters(clusters)
        self.validate(len(arr))
        return np.concatenate([np.asarray(arr[c]) for c in self.indices], axis=0)


def apply_modification(clusters, mod: Modification) -> np.ndarray:
    """A copy of ``clusters`` (K, P, 3) with the modified clusters replaced: one cluster by its modified version,
    a list of them by their union modified as one body and split back into its clusters."""
    arr = as_clusters(clusters)
    return with_region(arr, mod, mod.apply_to_cloud(mod.region(arr)))


def with_region(clusters, mod: Modification, region) -> np.ndarray:
    """A copy of ``clusters`` (K, P, 3) with ``mod``'s clusters replaced by ``region`` (len(mod.indices) * P, 3),
    split back in index order (P points each): the inverse of ``Modification.region``."""
    arr = as_clusters(clusters)
    mod.validate(len(arr))
    out = np.array(arr, copy=True)
    p = arr.shape[1]
    for n, c in enumerate(mod.indices):
        out[c] = region[n * p:(n + 1) * p]
    return out


def modified_region(clusters, mod: Modification) -> np.ndarray:
    """The sub-goal of the modified region: the union of ``mod``'s clusters after ``apply_modification``."""
    return mod.region(apply_modification(clusters, mod))


def apply_modifications(clusters, mods: Sequence[Modification]) -> np.ndarray:
    """Apply ``mods`` in order to a copy of ``clusters`` (K, P, 3); returns the (K, P, 3) result."""
    out = np.array(as_clusters(clusters), copy=True)
    for mod in mods:
        out = apply_modification(out, mod)
    return out
