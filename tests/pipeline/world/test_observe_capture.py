"""capture: a realistic fused RGB-D cloud: the clay's visible surface, table, background, noise."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.common.seeding import make_rng
from pipeline.world.base import Capture
from pipeline.world.cameras import DepthNoise, capture_cameras
from pipeline.world.observe import CaptureConfig, capture

CENTRE = np.array([0.0, 0.0, 0.02])
RADIUS = 0.02


def _ball(seed: int = 0, n: int = 6000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return (CENTRE + d * RADIUS * rng.random((n, 1)) ** (1 / 3)).astype(np.float32)


@pytest.fixture(scope="module")
def ball():
    return _ball()


@pytest.fixture(scope="module")
def cap(ball) -> Capture:
    return capture(ball, make_rng(7, "observe"))


def _workspace(points):
    return (np.abs(points[:, 0]) < 0.06) & (np.abs(points[:, 1]) < 0.06) & (points[:, 2] > -0.01) & (points[:, 2] < 0.1)


def _is_clay_colour(colors):
    return colors[:, 0] - colors[:, 2] > 0.2


def test_types_and_ranges(cap):
    assert isinstance(cap, Capture)
    assert cap.points.dtype == np.float32 and cap.colors.dtype == np.float32
    assert cap.points.shape == cap.colors.shape and cap.points.shape[1] == 3
    assert np.isfinite(cap.points).all()
    assert cap.colors.min() >= 0.0 and cap.colors.max() <= 1.0
    assert len(cap.points) > 50_000


def test_clay_points_lie_on_the_surface_not_inside(cap):
    r = np.linalg.norm(cap.points - CENTRE, axis=1)
    clay = _workspace(cap.points) & (cap.points[:, 2] > 0.004) & _is_clay_colour(cap.colors)
    assert clay.sum() > 1000
    err = np.abs(r[clay] - RADIUS)
    assert np.median(err) < 0.0012
    assert np.mean(err < 0.003) > 0.95  # the rest are flying pixels and calibration error
    deep = r < RADIUS - 0.004  # deep inside the clay: nothing a camera could see
    assert deep.sum() <= 0.002 * clay.sum()


def test_table_and_background_are_there(cap):
    p = cap.points
    table = _workspace(p) & (np.abs(p[:, 2]) < 0.003) & (np.linalg.norm(p[:, :2], axis=1) > RADIUS + 0.01)
    assert table.sum() > 5000
    assert (p[:, 2] < -0.5).sum() > 100 or (np.abs(p[:, :2]) > 0.3).any(axis=1).sum() > 100  # floor / wall
    outside = (np.abs(p[:, :2]) > 0.1).any(axis=1)
    assert outside.mean() > 0.3  # perception has to crop
    # the table's depth noise: a few tenths of a millimetre, as a D415 at 40-60 cm
    far = _workspace(p) & (np.linalg.norm(p[:, :2], axis=1) > 0.04) & (np.abs(p[:, 2]) < 0.01)
    assert 0.0002 < p[far, 2].std() < 0.002


def test_clay_colour_separates_from_table_by_a_threshold(cap):
    p, c = cap.points, cap.colors
    r = np.linalg.norm(p - CENTRE, axis=1)
    ws = _workspace(p)
    on_clay = ws & (np.abs(r - RADIUS) < 0.0015) & (p[:, 2] > 0.004)
    on_table = ws & (np.abs(p[:, 2]) < 0.002) & (r > RADIUS + 0.006)
    assert (_is_clay_colour(c[on_clay])).mean() > 0.97
    assert (~_is_clay_colour(c[on_table])).mean() > 0.995


def test_four_cameras_see_every_side(cap):
    p, c = cap.points, cap.colors
    clay = _workspace(p) & (p[:, 2] > 0.006) & _is_clay_colour(c)
    q = p[clay] - CENTRE
    side = 0.8 * RADIUS
    for axis in (0, 1):
        assert (q[:, axis] > side).sum() > 100
        assert (q[:, axis] < -side).sum() > 100


@pytest.mark.parametrize("i", range(4))
def test_each_camera_sees_its_own_side_unblocked(ball, i):
    """cam0..cam3 sit on +x, +y, -x, -y; nothing in the background blocks any of them."""
    cams = capture_cameras(424, 240, 0.40)[i:i + 1]
    c = capture(ball, make_rng(0), cameras=cams)
    clay = _workspace(c.points) & (c.points[:, 2] > 0.006) & _is_clay_colour(c.colors)
    axis, sign = (0, 1, 0, 1)[i], (1, 1, -1, -1)[i]
    q = (c.points[clay] - CENTRE)[:, axis] * sign
    assert clay.sum() > 400
    near, far = (q > 0.8 * RADIUS).sum(), (q < -0.8 * RADIUS).sum()
    assert near > 100
    assert far <= 0.02 * near  # only the odd flying pixel behind the silhouette's edge


def test_seeded(ball):
    cfg = CaptureConfig(width=96, height=64)
    a = capture(ball, make_rng(3), config=cfg)
    b = capture(ball, make_rng(3), config=cfg)
    d = capture(ball, make_rng(4), config=cfg)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.colors, b.colors)
    assert len(a.points) != len(d.points) or not np.array_equal(a.points, d.points)


def test_noise_free_capture_is_exact(ball):
    cfg = CaptureConfig(width=160, height=96, noise=DepthNoise(sigma_at_1m=0, edge_dropout=0, flying_pixel=0,
                                                               random_dropout=0, grazing_cos=0),
                        calib_translation=0, calib_rotation_deg=0, background=False)
    c = capture(ball, make_rng(0), config=cfg)
    table = (np.abs(c.points[:, 2]) < 0.01) & (np.linalg.norm(c.points - CENTRE, axis=1) > RADIUS + 0.005)
    assert np.abs(c.points[table, 2]).max() < 1e-6  # the table top is z = 0 exactly
    assert (c.points[:, 2] < -0.05).sum() == 0  # no floor without a background


def test_empty_table_has_no_clay(rng):
    c = capture(np.zeros((0, 3), np.float32), make_rng(1), config=CaptureConfig(width=96, height=64))
    ws = _workspace(c.points) & (c.points[:, 2] > 0.004)
    assert ws.sum() == 0
    assert not _is_clay_colour(c.colors[_workspace(c.points)]).any()


def test_bad_input():
    with pytest.raises(InputError, match="Generator"):
        capture(_ball(n=100), 3)
    with pytest.raises(InputError, match=r"\(P, 3\)"):
        capture(np.zeros((4, 4)), make_rng(0))
