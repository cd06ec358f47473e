"""Camera geometry: projection conventions, intrinsics, poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.world.cameras import Camera, DepthNoise, capture_cameras, get_render_camera, render_cameras


def test_render_cameras_frame_the_workspace():
    corners = np.array([[x, y, z] for x in (-0.0375, 0.0375) for y in (-0.0375, 0.0375) for z in (0.0, 0.075)])
    for name in render_cameras.names():
        cam = get_render_camera(name)
        pc = cam.world_to_camera(corners)
        K = cam.intrinsics(224, 224)
        u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]
        v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
        assert (pc[:, 2] > 0).all()
        # every corner of the 5 x 5 x 5 grid is in view (a little margin allowed for the tall corners)
        assert (u > -10).all() and (u < 234).all() and (v > -10).all() and (v < 234).all(), name


def test_rotation_is_orthonormal_and_looks_at_target():
    cam = get_render_camera("iso")
    R = cam.rotation()
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0
    t = cam.world_to_camera(np.array([cam.target]))[0]
    np.testing.assert_allclose(t[:2], 0, atol=1e-12)
    np.testing.assert_allclose(cam.camera_to_world(cam.world_to_camera(np.eye(3))), np.eye(3), atol=1e-12)
    pose = cam.gl_pose()  # OpenGL: looks along -z
    np.testing.assert_allclose(-pose[:3, 2], R[:, 2])


def test_top_camera_image_axes():
    cam = get_render_camera("top")
    pc = cam.world_to_camera(np.array([[0.01, 0, 0], [0, 0.01, 0]]))
    assert pc[0, 0] > 0  # +x is to the right
    assert pc[1, 1] < 0  # +y is up (image y runs down)


def test_capture_cameras_ring():
    cams = capture_cameras(424, 240, 0.45, 45.0)
    assert len(cams) == 4
    for i, c in enumerate(cams):
        eye = np.array(c.eye) - np.array(c.target)
        assert abs(np.linalg.norm(eye) - 0.45) < 1e-9
        assert abs(math.degrees(math.asin(eye[2] / 0.45)) - 45.0) < 1e-6
        az = math.degrees(math.atan2(eye[1], eye[0])) % 360
        assert abs(az - 90 * i) < 1e-6
        K = c.intrinsics()
        assert K[0, 2] == 212 and K[1, 2] == 120


def test_bad_cameras_raise():
    with pytest.raises(InputError, match="up is parallel"):
        Camera("c", (0, 0, 1), (0, 0, 0), up=(0, 0, 1)).rotation()
    with pytest.raises(InputError, match="three finite"):
        Camera("c", (0, 0), (0, 0, 0))
    with pytest.raises(InputError, match="coincide"):
        Camera("c", (0, 0, 0), (0, 0, 0))


def test_depth_noise_grows_with_depth_squared(rng):
    noise = DepthNoise(random_dropout=0, edge_dropout=0, flying_pixel=0)
    stds = []
    for d in (0.3, 0.6, 1.2):
        z = noise.apply(np.full((200, 200), d), np.ones((200, 200)), rng)
        stds.append(np.nanstd(z))
    assert 3.2 < stds[1] / stds[0] < 4.8 and 3.2 < stds[2] / stds[1] < 4.8
    assert abs(stds[1] - noise.sigma_at_1m * 0.36) < 0.2 * noise.sigma_at_1m * 0.36


def test_depth_noise_drops_grazing_and_edge_pixels(rng):
    noise = DepthNoise(random_dropout=0, flying_pixel=0)
    z = np.full((100, 100), 0.5)
    z[:, 50:] = 0.6  # a depth edge down the middle
    cos = np.ones_like(z)
    cos[:20] = 0.05  # a band seen at a grazing angle
    out = noise.apply(z, cos, rng)
    assert np.isnan(out[:20]).mean() > 0.7
    assert np.isnan(out[40:, 49:51]).mean() > 0.3  # edge pixels
    assert np.isnan(out[40:, 10:40]).mean() == 0  # flat, facing the camera: all kept
    far = noise.apply(np.full((10, 10), 2.0), np.ones((10, 10)), rng)
    assert np.isnan(far).all()  # beyond max_depth
