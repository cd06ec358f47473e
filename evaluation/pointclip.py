"""PointCLIP-v2 scores: a point cloud's realistic projection to depth maps, then CLIP.

This is PointCLIP-v2's zero-shot code (Zhu et al. 2023; github.com/yangyangyang127/PointCLIP_V2 at
commit 0b5aee8eca534593a6e4a5b249e9468474f16d4c, ``zeroshot_cls/``), rewritten in plain torch (CPU or
GPU, no torch_scatter). "mv_utils_zs.py:N" and "zeroshot.py:N" below are lines of
``zeroshot_cls/trainers/`` at that commit. With the default :class:`ProjectionConfig`, :func:`project`
reproduces ``Realistic_Projection().get_img`` (channel 0) to float rounding; the stored reference maps in
``tests/evaluation/data/pointclip_reference/`` check it.

For each cloud and each of the 10 views (:data:`VIEW_ANGLES`, mv_utils_zs.py:139-164):

1. frame: the reference's clouds are ModelNet40's, y up; DESIGN.md's world is z up, so with
   ``up_axis="z"`` a cloud is first turned into that frame, (x, y, z) -> (x, z, -y) (exact; the view
   with azimuth 0 then looks from -y);
2. rotate: ``p @ R1 @ R2 - t`` with R1 the view's Euler rotation, R2 its 20 (side) or 12 (top, bottom)
   degree tilt "to reveal more surface" and t = (-0.5, -0.5, -1.5) (mv_utils_zs.py:193-207);
3. normalise per view: centre on the rotated cloud's bounding-box centre, divide by its largest box
   extent and double (so the longest side spans [-1, 1]), then scale x and y by ``obj_ratio``
   (mv_utils_zs.py:106-111);
4. voxelise into a (depth_bins, R, R) grid: x, y -> ceil((c + 1) / 2 * R) clipped to 1..R-2, depth
   z -> ((z + 1) / 2 + depth_bias) / (1 + depth_bias) * (depth_bins - 2), its ceiling the bin; each
   voxel holds the largest depth value of its points, empty voxels ``background``; image rows follow
   the rotated x, columns y (mv_utils_zs.py:113-130);
5. densify: a (densify_z, densify, densify) max-pool with padding (0, densify_pad, densify_pad), stride
   1: the maps come out R + 2 * densify_pad - densify + 1 = 110 pixels wide (mv_utils_zs.py:25-27, 36);
6. smooth: a (smooth_z, smooth_xy, smooth_xy) Gaussian convolution (sigma ``smooth_sigma`` in the
   image plane, ``smooth_sigma_z`` in depth), zero padding that keeps the size (mv_utils_zs.py:28-33, 37);
7. squeeze: the maximum over depth (the nearest surface: the camera looks along -z), divided by each
   map's maximum, then ``1 - map``: white background, dark near surfaces (mv_utils_zs.py:38-40).

Scoring (zeroshot.py): the maps are resized to CLIP's input (bilinear, ``align_corners=True``), repeated
to 3 channels and given to CLIP's image tower *without* CLIP's mean/std normalisation (zeroshot.py:73-86;
``PointClipConfig.clip_normalise`` turns it on). Per-view image features and each prompt's text
feature are L2-normalised. The reference's logit is ``100 * concat_v(w_v f_v) . concat_v(t) /
|concat_v(t)|`` = ``100 / sqrt(V) * sum_v w_v cos(f_v, t)`` (zeroshot.py:17-21, 55-56, 88-99), see
:meth:`PointClipScorer.logits`; the score written to scores.json is the same sum on the cosine scale,
the weighted mean ``sum_v w_v cos(f_v, t) / sum_v w_v`` (a positive multiple of the logit, so it ranks
prompts and clouds the same way). One prompt is one sentence, encoded once and used for every view; a
template is filled with the shape's name before encoding (evaluation/templates.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from pipeline.common.errors import InputError

# Euler angles (x, y, z) in radians of the reference's 10 views, then of each view's tilt
# (mv_utils_zs.py:139-164, `_views[:, 0]` and `_views_bias[:, 0]`). In the reference's y-up frame the
# cameras sit at azimuth 45, 135, 225, 315, 0, 90, 180, 270 degrees and elevation 20, then at elevation
# -78 (below) and +78 (above).
VIEW_ANGLES: tuple[tuple[float, float, float], ...] = (
    (1 * math.pi / 4, 0.0, math.pi / 2), (3 * math.pi / 4, 0.0, math.pi / 2),
    (5 * math.pi / 4, 0.0, math.pi / 2), (7 * math.pi / 4, 0.0, math.pi / 2),
    (0 * math.pi / 2, 0.0, math.pi / 2), (1 * math.pi / 2, 0.0, math.pi / 2),
    (2 * math.pi / 2, 0.0, math.pi / 2), (3 * math.pi / 2, 0.0, math.pi / 2),
    (0.0, -math.pi / 2, math.pi / 2), (0.0, math.pi / 2, math.pi / 2),
)
VIEW_TILTS: tuple[tuple[float, float, float], ...] = ((0.0, math.pi / 9, 0.0),) * 8 + ((0.0, math.pi / 15, 0.0),) * 2
VIEW_TRANSLATION = (-0.5, -0.5, -1.5)  # mv_utils_zs.py:6 (TRANS) and 140-149; cancelled by step 3

# The reference's searched view weights (trainers/best_param.py:7-10, 17-20), keyed by data set and
# CLIP backbone. The default is ModelNet40 with ViT-B/32, the project's default CLIP (ViT-B-32, openai).
REFERENCE_VIEW_WEIGHTS: dict[str, tuple[float, ...]] = {
    "modelnet40_rn50": (0.75, 0.75, 0.75, 0.75, 0.25, 0.5, 1.0, 1.0, 0.25, 0.25),
    "modelnet40_rn101": (0.75, 0.75, 0.75, 0.25, 0.5, 1.0, 0.75, 0.25, 0.25, 0.25),
    "modelnet40_vit_b16": (0.75, 0.75, 0.75, 0.25, 0.75, 1.0, 0.25, 1.0, 0.75, 0.25),
    "modelnet40_vit_b32": (0.75, 0.75, 0.75, 0.75, 0.25, 0.5, 0.5, 0.75, 0.5, 0.5),
    "scanobjectnn_rn50": (0.75, 0.75, 0.75, 1.0, 1.0, 1.0, 1.0, 1.0, 0.25, 0.25),
    "scanobjectnn_rn101": (0.50, 0.50, 0.50, 0.75, 0.50, 1.00, 1.00, 0.75, 0.25, 0.25),
    "scanobjectnn_vit_b16": (0.75, 0.75, 0.75, 0.5, 0.5, 1.0, 0.75, 1.0, 0.25, 0.25),
    "scanobjectnn_vit_b32": (0.75, 0.75, 0.75, 0.5, 0.75, 0.75, 0.5, 1.0, 0.5, 0.75),
}
DEFAULT_VIEW_WEIGHTS = "modelnet40_vit_b32"
LOGIT_SCALE = 100.0  # zeroshot.py:99
UP_AXES = ("z", "y")


@dataclass
class ProjectionConfig:
    """PointCLIP-v2's realistic projection; the defaults are the reference's ``params`` (mv_utils_zs.py:9-12)."""

    views: int = 10  # how many of the 10 views to use, in order (1..10); the reference uses all 10
    resolution: int = 112  # R, the grid's side in voxels ('resolution'); maps are R + 2*densify_pad - densify + 1
    depth_bins: int = 8  # voxels along the view axis ('depth'); depths fill bins 1..depth_bins-2
    obj_ratio: float = 0.8  # image-plane scale of the normalised cloud ('obj_ratio')
    depth_bias: float = 0.2  # offset of the depth value before quantising ('depth_bias')
    background: float = 0.0  # value of empty voxels ('bg_clr')
    densify: int = 7  # odd max-pool kernel in the image plane ('maxpoolxy'; 1: off)
    densify_pad: int = 2  # its padding ('maxpoolpadxy'), 0..densify//2; 2 < 7//2 crops 2 pixels
    densify_z: int = 1  # odd max-pool kernel along depth ('maxpoolz', padding 'maxpoolpadz' = densify_z//2 = 0)
    smooth_xy: int = 3  # odd Gaussian kernel in the image plane ('convxy', padding 'convpadxy' = smooth_xy//2)
    smooth_z: int = 1  # odd Gaussian kernel along depth ('convz', padding 'convpadz' = smooth_z//2)
    smooth_sigma: float = 3.0  # Gaussian sigma in the image plane, voxels ('convsigmaxy')
    smooth_sigma_z: float = 1.0  # Gaussian sigma along depth, voxels ('convsigmaz')
    invert: bool = True  # 1 - map: white background, dark near surfaces (mv_utils_zs.py:40)
    up_axis: str = "z"  # the clouds' up axis: "z" (DESIGN.md's world) is turned into the reference's "y"


@dataclass
class PointClipConfig:
    """PointCLIP-v2 scoring: the projection, how views are weighted, how maps become CLIP pixels."""

    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    # one weight >= 0 per view; None: REFERENCE_VIEW_WEIGHTS[DEFAULT_VIEW_WEIGHTS], its first `views`
    view_weights: tuple[float, ...] | None = None
    clip_normalise: bool = False  # apply CLIP's mean/std to the maps (the reference does not)
    align_corners: bool = True  # bilinear resize to CLIP's input with align_corners (zeroshot.py:75)


def map_size(cfg: ProjectionConfig) -> int:
    """Side in pixels of the depth maps :func:`project` returns (110 for the defaults)."""
    return int(cfg.resolution) + 2 * int(cfg.densify_pad) - int(cfg.densify) + 1


def check_projection(cfg: ProjectionConfig) -> ProjectionConfig:
    """Validate a projection config; a bad value is an InputError naming the field."""
    if not 1 <= int(cfg.views) <= len(VIEW_ANGLES):
        raise InputError(f"views must be 1..{len(VIEW_ANGLES)}", field="pointclip.projection.views", value=cfg.views)
    if int(cfg.resolution) < 3:
        raise InputError("must be 3 or more", field="pointclip.projection.resolution", value=cfg.resolution)
    if int(cfg.depth_bins) < 3:
        raise InputError("must be 3 or more", field="pointclip.projection.depth_bins", value=cfg.depth_bins)
    for name in ("densify", "densify_z", "smooth_xy", "smooth_z"):
        v = int(getattr(cfg, name))
        if v < 1 or v % 2 == 0:
            raise InputError("kernel sizes are odd and 1 or more", field=f"pointclip.projection.{name}", value=v)
    if not 0 <= int(cfg.densify_pad) <= int(cfg.densify) // 2:
        raise InputError("must be 0..densify//2", field="pointclip.projection.densify_pad", value=cfg.densify_pad)
    if map_size(cfg) < 1:
        raise InputError("resolution leaves no pixels after densify", field="pointclip.projection.resolution",
                         value=cfg.resolution)
    if not 0 < cfg.obj_ratio <= 1:
        raise InputError("obj_ratio must be in (0, 1]", field="pointclip.projection.obj_ratio", value=cfg.obj_ratio)
    if not 0 <= cfg.depth_bias:
        raise InputError("depth_bias must be >= 0", field="pointclip.projection.depth_bias", value=cfg.depth_bias)
    for name in ("smooth_sigma", "smooth_sigma_z"):
        if not getattr(cfg, name) > 0:
            raise InputError("must be > 0", field=f"pointclip.projection.{name}", value=getattr(cfg, name))
    if cfg.up_axis not in UP_AXES:
        raise InputError(f"up_axis must be one of {', '.join(UP_AXES)}", field="pointclip.projection.up_axis",
                         value=cfg.up_axis)
    return cfg


def view_weights(cfg: PointClipConfig) -> np.ndarray:
    """(V,) float64 weights, validated: one per view, each >= 0, not all zero."""
    v = int(cfg.projection.views)
    if cfg.view_weights is None:
        return np.asarray(REFERENCE_VIEW_WEIGHTS[DEFAULT_VIEW_WEIGHTS][:v], dtype=np.float64)
    w = np.asarray(cfg.view_weights, dtype=np.float64)
    if w.shape != (v,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise InputError(f"view_weights must be {v} finite numbers >= 0, not all 0",
                         field="pointclip.view_weights", value=list(cfg.view_weights))
    return w


def _euler_matrices(angles):
    """(V, 3, 3) float32 ``X(a) @ Y(b) @ Z(c)`` of (V, 3) float32 angles (mv_utils_zs.py:45-93)."""
    import torch

    x, y, z = angles[:, 0], angles[:, 1], angles[:, 2]
    zero = z.detach() * 0
    one = zero.detach() + 1
    zmat = torch.stack([torch.cos(z), -torch.sin(z), zero, torch.sin(z), torch.cos(z), zero, zero, zero, one], 1)
    ymat = torch.stack([torch.cos(y), zero, torch.sin(y), zero, one, zero, -torch.sin(y), zero, torch.cos(y)], 1)
    xmat = torch.stack([one, zero, zero, zero, torch.cos(x), -torch.sin(x), zero, torch.sin(x), torch.cos(x)], 1)
    return xmat.reshape(-1, 3, 3) @ ymat.reshape(-1, 3, 3) @ zmat.reshape(-1, 3, 3)


def view_matrices(views: int = 10, device="cpu"):
    """The reference's (rot_mat, rot_mat2, translation): (V, 3, 3), (V, 3, 3), (V, 1, 3) float32 torch.

    A row-vector point ``p`` goes to ``p @ rot_mat @ rot_mat2 - translation`` (mv_utils_zs.py:168-174, 204-206).
    """
    import torch

    a = torch.tensor(np.asarray(VIEW_ANGLES[:views])).float()
    b = torch.tensor(np.asarray(VIEW_TILTS[:views])).float()
    t = torch.tensor(np.asarray([VIEW_TRANSLATION] * views)).float().unsqueeze(1)
    return (_euler_matrices(a).transpose(1, 2).to(device), _euler_matrices(b).transpose(1, 2).to(device),
            t.to(device))


def view_rotations(views: int = 10, up_axis: str = "z") -> np.ndarray:
    """(V, 3, 3) float64 rotations from the clouds' frame to each view's: ``cam = M @ p``.

    Rows: the image's down (row) axis, its right (column) axis, and the direction to the camera.
    """
    r1, r2, _ = view_matrices(views)
    m = np.transpose((r1.double() @ r2.double()).numpy(), (0, 2, 1))
    return m @ _frame_matrix(up_axis)


def _frame_matrix(up_axis: str) -> np.ndarray:
    """3x3 rotation from the clouds' frame to the reference's y-up frame."""
    if up_axis == "z":
        return np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # (x, y, z) -> (x, z, -y)
    return np.eye(3)


def to_reference_frame(points, up_axis: str = "z"):
    """(N, 3) points as float32 torch in the reference's y-up frame (exact: a signed column permutation)."""
    import torch

    pts = torch.as_tensor(np.asarray(points) if not isinstance(points, torch.Tensor) else points,
                          dtype=torch.float32)
    if up_axis == "z":
        pts = torch.stack([pts[:, 0], pts[:, 2], -pts[:, 1]], 1)
    return pts


def _check_cloud(cloud, i: int) -> None:
    shape = tuple(cloud.shape)
    if len(shape) != 2 or shape[1] != 3 or shape[0] < 1:
        raise ValueError(f"cloud {i} must be (N, 3) with N >= 1, got {shape}")


def gaussian_kernel(cfg: ProjectionConfig):
    """The (1, 1, smooth_z, smooth_xy, smooth_xy) float32 smoothing kernel, summing to 1 (mv_utils_zs.py:209-224)."""
    import torch

    k, d = int(cfg.smooth_xy), int(cfg.smooth_z)
    xs = np.arange(k, dtype=np.float32) - k // 2
    k1 = np.exp(-(xs ** 2) / (2 * cfg.smooth_sigma ** 2)).astype(np.float32)
    k2 = torch.from_numpy(k1[..., None] @ k1[None, ...])
    k2 = k2 / k2.sum()
    zs = np.arange(d, dtype=np.float32) - d // 2
    kz = torch.from_numpy(np.exp(-(zs ** 2) / (2 * cfg.smooth_sigma_z ** 2)).astype(np.float32))
    k3 = k2[None].repeat(d, 1, 1) * kz[:, None, None]
    return (k3 / torch.sum(k3)).reshape(1, 1, d, k, k)


def cloud_grid(cloud, cfg: ProjectionConfig, device="cpu"):
    """One cloud's (V, depth_bins, R, R) float32 grid of depth values (steps 1-4 of the module doc)."""
    import torch

    V, D, R = int(cfg.views), int(cfg.depth_bins), int(cfg.resolution)
    rot1, rot2, trans = view_matrices(V, device)
    pts = to_reference_frame(cloud, cfg.up_axis).to(device)
    pts = pts.unsqueeze(0).expand(V, -1, -1)
    pts = torch.matmul(torch.matmul(pts, rot1), rot2) - trans  # mv_utils_zs.py:204-206
    pmax, pmin = pts.max(dim=1)[0], pts.min(dim=1)[0]  # mv_utils_zs.py:106-111
    pcent = ((pmax + pmin) / 2)[:, None, :]
    # the reference has no guard: a cloud of one point (extent 0) would give NaN maps
    prange = (pmax - pmin).max(dim=-1)[0][:, None, None].clamp_min(torch.finfo(torch.float32).tiny)
    pts = (pts - pcent) / prange * 2.
    pts[:, :, :2] = pts[:, :, :2] * cfg.obj_ratio
    db = cfg.depth_bias  # mv_utils_zs.py:113-126
    x = ((pts[:, :, 0] + 1) / 2 * R).ceil_()
    y = ((pts[:, :, 1] + 1) / 2 * R).ceil_()
    z = ((pts[:, :, 2] + 1) / 2 + db) / (1 + db) * (D - 2)
    z_int = z.ceil().clamp_(0, D - 1)  # the clamp only guards against rounding (z is in [0, D-2])
    x, y, z = torch.clip(x, 1, R - 2), torch.clip(y, 1, R - 2), torch.clip(z, 1, D - 2)
    index = (z_int * R * R + y * R + x).long()
    grid = torch.full((V, D * R * R), float(cfg.background), dtype=torch.float32, device=device)
    grid.scatter_reduce_(1, index, z, reduce="amax", include_self=True)  # torch_scatter's max (:127-129)
    return grid.view(V, D, R, R).permute(0, 1, 3, 2)  # rows follow x, columns y (:130)


def window_max(x, k: int, pad: int, dim: int):
    """Max over windows of ``k`` along ``dim``, stride 1, ``pad`` cells of -inf on each side (as MaxPool3d).

    Exact (a maximum is the same in any order), by doubling windows: 1, 2, 4, ... up to ``k``.
    """
    import torch

    if pad:
        shape = list(x.shape)
        shape[dim] = pad
        edge = x.new_full(shape, -math.inf)
        x = torch.cat([edge, x, edge], dim)
    n, w = x.shape[dim] - k + 1, 1
    while w < k:
        s = min(w, k - w)
        m = x.shape[dim] - s
        x = torch.maximum(x.narrow(dim, 0, m), x.narrow(dim, s, m))
        w += s
    return x.narrow(dim, 0, n)


def gaussian_smooth(x, cfg: ProjectionConfig):
    """(M, D, S, S) convolved with :func:`gaussian_kernel`, zero padding that keeps the size (as Conv3d).

    A sum of shifted copies, tap by tap in the kernel's order: on CPU it equals torch's Conv3d bit for
    bit on the reference's maps and is many times faster for a 1 x 3 x 3 kernel.
    """
    import torch.nn.functional as F

    kernel = gaussian_kernel(cfg)[0, 0]
    kd, kxy = kernel.shape[0], kernel.shape[1]
    if kd == 1 and kxy == 1:
        return x * float(kernel[0, 0, 0])
    M, D, S, _ = x.shape
    pz, p = kd // 2, kxy // 2
    xp = F.pad(x, (p, p, p, p, pz, pz))
    out = x.new_zeros(x.shape)
    for dz in range(kd):
        for i in range(kxy):
            for j in range(kxy):
                out.add_(xp[:, dz:dz + D, i:i + S, j:j + S], alpha=float(kernel[dz, i, j]))
    return out


def grids_to_maps(grid, cfg: ProjectionConfig):
    """(M, D, R, R) grids to (M, S, S) maps: densify, smooth, squeeze, normalise (steps 5-7; Grid2Image)."""
    import torch

    x = grid.contiguous()
    for k, pad, dim in ((int(cfg.densify), int(cfg.densify_pad), 3), (int(cfg.densify), int(cfg.densify_pad), 2),
                        (int(cfg.densify_z), int(cfg.densify_z) // 2, 1)):
        if k > 1:
            x = window_max(x, k, pad, dim)
    x = gaussian_smooth(x.contiguous(), cfg)
    img = torch.max(x, dim=1)[0]  # squeeze: (M, S, S)
    img = img / torch.max(torch.max(img, dim=-1)[0], dim=-1)[0][:, None, None]
    if cfg.invert:
        img = 1 - img
    return img


def project(clouds: Sequence, cfg: ProjectionConfig | None = None, device: str = "cpu"):
    """Depth maps of B clouds in V views: (B, V, S, S) float32 torch tensor in [0, 1], S = :func:`map_size`.

    clouds: a sequence of (N_b, 3) arrays or tensors (metres, any position and scale; N_b may differ),
    z up unless ``cfg.up_axis`` says "y". With ``invert`` (default) the background is 1 and nearer
    surfaces are darker.
    """
    import torch

    cfg = check_projection(cfg or ProjectionConfig())
    B, V, S = len(clouds), int(cfg.views), map_size(cfg)
    if B == 0:
        return torch.zeros(0, V, S, S)
    for b, c in enumerate(clouds):
        _check_cloud(c, b)
    grid = torch.cat([cloud_grid(c, cfg, device) for c in clouds])
    return grids_to_maps(grid, cfg).view(B, V, S, S)


def maps_to_pixels(maps, image_size: int, mean: Sequence[float], std: Sequence[float], *,
                   normalise: bool = False, align_corners: bool = True):
    """Depth maps (B, V, S, S) in [0, 1] to CLIP pixels (B*V, 3, image_size, image_size).

    As the reference (zeroshot.py:73-76): bilinear resize with ``align_corners``, 3 equal channels, no
    mean/std normalisation unless ``normalise``.
    """
    import torch
    import torch.nn.functional as F

    B, V, S, _ = maps.shape
    x = maps.reshape(B * V, 1, S, S)
    if S != image_size:
        x = F.interpolate(x, size=(image_size, image_size), mode="bilinear", align_corners=align_corners)
    x = x.expand(-1, 3, -1, -1)
    if not normalise:
        return x
    m = torch.tensor(mean, dtype=x.dtype, device=x.device)[None, :, None, None]
    s = torch.tensor(std, dtype=x.dtype, device=x.device)[None, :, None, None]
    return (x - m) / s


class PointClipScorer:
    """PointCLIP-v2 scores of clouds against texts, with a :class:`ClipScorer`'s model."""

    def __init__(self, clip_scorer, cfg: PointClipConfig | None = None):
        self.clip = clip_scorer
        self.cfg = cfg or PointClipConfig()
        check_projection(self.cfg.projection)
        self.weights = view_weights(self.cfg)

    def pixels(self, clouds: Sequence):
        """CLIP input pixels (B*V, 3, S, S) of the clouds' depth maps."""
        b = self.clip.bundle
        maps = project(clouds, self.cfg.projection, device=self.clip.device)
        return maps_to_pixels(maps, b.image_size, b.mean, b.std, normalise=bool(self.cfg.clip_normalise),
                              align_corners=bool(self.cfg.align_corners))

    def view_scores(self, clouds: Sequence, texts: Sequence[str]) -> np.ndarray:
        """Per-view cosine similarities (B, V, T) float64."""
        feats = self.clip.pixel_features(self.pixels(clouds))  # (B*V, D), L2-normalised
        txt = self.clip.text_features(list(texts))  # (T, D), L2-normalised
        sims = (feats @ txt.T).double().numpy()
        return sims.reshape(len(clouds), self.cfg.projection.views, len(texts))

    def score(self, clouds: Sequence, texts: Sequence[str]) -> np.ndarray:
        """Weighted mean over views of the cosine similarities: (B, T) float64 in [-1, 1]."""
        if not len(clouds) or not len(texts):
            return np.zeros((len(clouds), len(texts)))
        per_view = self.view_scores(clouds, texts)
        w = self.weights / self.weights.sum()
        return np.einsum("bvt,v->bt", per_view, w)

    def logits(self, clouds: Sequence, texts: Sequence[str]) -> np.ndarray:
        """The reference's zero-shot logits (B, T): ``100 / sqrt(V) * sum_v w_v cos(f_v, t)`` (zeroshot.py:99)."""
        if not len(clouds) or not len(texts):
            return np.zeros((len(clouds), len(texts)))
        per_view = self.view_scores(clouds, texts)
        return LOGIT_SCALE / math.sqrt(per_view.shape[1]) * np.einsum("bvt,v->bt", per_view, self.weights)
