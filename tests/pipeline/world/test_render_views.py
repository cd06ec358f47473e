"""render_views: shapes, where the clay shows, both backends agree, the rasteriser matches ray casting."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.world import render as R
from pipeline.world.cameras import Camera, get_render_camera, orbit_camera
from pipeline.world.surface import sample_balls

X_CELLS = [(0, 0, 0), (1, 1, 0), (2, 2, 0), (3, 3, 0), (4, 4, 0), (0, 4, 0), (1, 3, 0), (3, 1, 0), (4, 0, 0)]


def _pyrender_ok() -> bool:
    try:
        R.RENDERERS.get("pyrender")
        return True
    except Exception:  # noqa: BLE001
        return False


needs_gl = pytest.mark.skipif(not _pyrender_ok(), reason="OpenGL (pyrender on OSMesa) cannot start here")


@pytest.fixture(scope="module")
def x_shape():
    return sample_balls(X_CELLS, np.random.default_rng(1), per_ball=800)


@pytest.mark.parametrize("backend", ["numpy", pytest.param("pyrender", marks=needs_gl)])
def test_shapes_and_dtype(backend, x_shape):
    out = R.render_views(x_shape, ("top", "iso"), (64, 96), backend=backend)
    assert set(out) == {("top", 64), ("top", 96), ("iso", 64), ("iso", 96)}
    for (cam, px), im in out.items():
        assert im.shape == (px, px, 3) and im.dtype == np.uint8


@pytest.mark.parametrize("backend", ["numpy", pytest.param("pyrender", marks=needs_gl)])
def test_top_view_centre_is_clay_corners_are_table(backend):
    one = sample_balls([(2, 2, 0)], np.random.default_rng(2), per_ball=1500)
    im = R.render_views(one, ("top",), 128, backend=backend)[("top", 128)]
    mask = R.clay_mask(im)
    assert mask[60:68, 60:68].all()  # the ball is about 15 px across
    for corner in (im[:8, :8], im[:8, -8:], im[-8:, :8], im[-8:, -8:]):
        assert not R.clay_mask(corner).any()
        assert np.ptp(corner.reshape(-1, 3).mean(0)) < 12  # neutral grey table
    # the ball covers about its projected size: radius 7.5 mm at ~0.4 m, 19 degrees over 128 px
    assert 0.5 < mask.sum() / (np.pi * (0.0075 / (2 * 0.385 * np.tan(np.radians(9.5))) * 128) ** 2) < 1.6


def test_clay_sits_where_the_cell_is():
    """Top view: +x is right, +y is up in the image."""
    im = R.render_views(sample_balls([(4, 2, 0)], np.random.default_rng(3)), ("top",), 128, backend="numpy")
    ys, xs = np.nonzero(R.clay_mask(im[("top", 128)]))
    assert xs.mean() > 64 + 20 and abs(ys.mean() - 64) < 6
    im = R.render_views(sample_balls([(2, 4, 0)], np.random.default_rng(3)), ("top",), 128, backend="numpy")
    ys, xs = np.nonzero(R.clay_mask(im[("top", 128)]))
    assert ys.mean() < 64 - 20 and abs(xs.mean() - 64) < 6


def test_taller_object_covers_more_rows_in_iso():
    rng = np.random.default_rng(4)
    short = sample_balls([(2, 2, 0)], rng, per_ball=800)
    tall = sample_balls([(2, 2, 0), (2, 2, 1), (2, 2, 2)], rng, per_ball=800)
    rows = []
    for p in (short, tall):
        m = R.clay_mask(R.render_views(p, ("iso",), 128, backend="numpy")[("iso", 128)])
        rows.append(np.count_nonzero(m.any(axis=1)))
    assert rows[1] > 1.8 * rows[0]


def test_shadow_darkens_the_table_away_from_the_key_light():
    ball = sample_balls([(2, 2, 0), (2, 2, 1)], np.random.default_rng(5), per_ball=800)
    empty = R.render_views(np.zeros((0, 3), np.float32), ("top",), 128, backend="numpy")[("top", 128)]
    lit = R.render_views(ball, ("top",), 128, backend="numpy")[("top", 128)]
    diff = empty.astype(int).sum(-1) - lit.astype(int).sum(-1)
    diff[R.clay_mask(lit)] = 0
    ys, xs = np.nonzero(diff > 30)
    assert len(ys) > 100  # a visible shadow
    key = R.RenderConfig().lights[0].direction()
    # the shadow falls opposite the key light: image x = +x, image y = -y
    assert np.sign(xs.mean() - 64) == -np.sign(key[0]) and np.sign(ys.mean() - 64) == np.sign(key[1])


def test_empty_cloud_is_an_empty_table():
    im = R.render_views(np.zeros((0, 3), np.float32), ("top", "iso"), 64, backend="numpy")
    assert not any(R.clay_mask(v).any() for v in im.values())


@needs_gl
@pytest.mark.parametrize("cam", ["top", "iso"])
def test_numpy_fallback_matches_pyrender_silhouette(x_shape, cam):
    a = R.render_views(x_shape, (cam,), 160, backend="numpy")[(cam, 160)]
    b = R.render_views(x_shape, (cam,), 160, backend="pyrender")[(cam, 160)]
    ma, mb = R.clay_mask(a), R.clay_mask(b)
    iou = (ma & mb).sum() / (ma | mb).sum()
    assert iou > 0.85
    # similar table brightness too
    assert abs(a[~ma].mean() - b[~mb].mean()) < 25


def test_auto_falls_back_to_numpy_and_logs_once(monkeypatch, caplog, x_shape):
    def broken(**_):
        raise RuntimeError("no OpenGL here")

    monkeypatch.setitem(R.renderers._items, "pyrender", broken)
    cache = R.RendererCache()
    monkeypatch.setattr(R, "RENDERERS", cache)
    with caplog.at_level(logging.WARNING, logger=R.__name__):
        a = R.render_views(x_shape, ("top",), 48, backend="auto")
        b = R.render_views(x_shape, ("top",), 48, backend="auto")
    assert sum("numpy renderer" in r.getMessage() for r in caplog.records) == 1
    np.testing.assert_array_equal(a[("top", 48)], R.render_views(x_shape, ("top",), 48, backend="numpy")[("top", 48)])
    assert a.keys() == b.keys()
    cache.reset()


def test_bad_names_list_the_valid_ones(x_shape):
    with pytest.raises(InputError, match="Available: numpy, pyrender"):
        R.render_views(x_shape, ("top",), 32, backend="vulkan")
    with pytest.raises(InputError, match="front, iso, side, top"):
        R.render_views(x_shape, ("diagonal",), 32, backend="numpy")
    with pytest.raises(InputError, match="px"):
        R.render_views(x_shape, ("top",), 2, backend="numpy")


def _reference_depth(vertices, faces, camera: Camera, w: int, h: int) -> np.ndarray:
    """Brute force: every pixel ray against every triangle (Moller-Trumbore), nearest hit depth."""
    origin, dirs = R.pixel_rays(camera, w, h)
    d = dirs.reshape(-1, 3)
    best = np.full(len(d), np.inf)
    for tri in faces:
        a, b, c = vertices[tri].astype(np.float64)
        e1, e2 = b - a, c - a
        pvec = np.cross(d, e2)
        det = pvec @ e1
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = origin - a
            u = (pvec @ s) * inv
            q = np.cross(s, e1)
            v = (d @ q) * inv
            t = (q @ e2) * inv
        hit = (det > 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)  # front faces only (CCW outward)
        best = np.where(hit & (t < best), t, best)
    return best.reshape(h, w)


@pytest.mark.parametrize("w,h", [(40, 40), (23, 17), (64, 48)])
def test_rasteriser_matches_brute_force_ray_casting(w, h):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2, radius=0.01)
    v = (m.vertices + [0.0, 0.0, 0.02]).astype(np.float32)
    f = m.faces.astype(np.int32)
    for cam in (get_render_camera("iso"), orbit_camera("c", (0, 0, 0.02), 0.1, 30, 20, 25, w, h)):
        fr = R.rasterize(v, f, cam, w, h)
        ref = _reference_depth(v, f, cam, w, h)
        both = np.isfinite(fr.depth) & np.isfinite(ref)
        # silhouettes agree except possibly at a few edge pixels, depths agree to a micron
        assert (np.isfinite(fr.depth) != np.isfinite(ref)).sum() <= 3
        assert both.sum() > 0.01 * w * h
        np.testing.assert_allclose(fr.depth[both], ref[both], atol=1e-6)


def test_table_texture_matches_pointwise_table_colour(x_shape):
    """The pyrender texture and the numpy backend's per-point lookup give the same table."""
    scene = R.build_scene(x_shape)
    tex = scene.table_texture()
    res = tex.shape[0]
    ij = np.random.default_rng(0).integers(0, res, size=(500, 2))
    xy = (ij + 0.5) * scene.texel - scene.config.table_half
    np.testing.assert_allclose(scene.table_albedo(xy), tex[ij[:, 1], ij[:, 0]], rtol=1e-4, atol=1e-5)
    assert tex.min() < 0.6 * tex.max()  # the shadow is in it


@needs_gl
def test_pyrender_contexts_are_recycled(monkeypatch, x_shape):
    """OSMesa holds memory per render until its context goes: worn-out renderers are replaced."""
    cache = R.RendererCache()
    monkeypatch.setattr(R, "RENDERERS", cache)
    monkeypatch.setattr(R.PyrenderRenderer, "RECYCLE_BYTES", 1)
    first = R.render_views(x_shape, ("top",), 48, backend="pyrender")[("top", 48)]
    backend = cache.get("pyrender")
    ctx = backend._renderers[(96, 96)]
    again = R.render_views(x_shape, ("top",), 48, backend="pyrender")[("top", 48)]
    assert backend._renderers[(96, 96)] is not ctx
    np.testing.assert_array_equal(first, again)  # a fresh context renders the same image
    cache.reset()


def test_escaped_particle_does_not_break_rendering(x_shape):
    p = np.concatenate([x_shape, [[3.0, -2.0, 1.0]]]).astype(np.float32)
    a = R.render_views(p, ("top",), 64, backend="numpy")[("top", 64)]
    b = R.render_views(x_shape, ("top",), 64, backend="numpy")[("top", 64)]
    np.testing.assert_array_equal(a, b)


@needs_gl
def test_torch_training_works_after_an_osmesa_render_in_one_process():
    """OSMesa's llvmpipe and triton (which torch loads at its first optimizer step, and open_clip at
    import) both bundle LLVM; triton loaded after an OSMesa context segfaulted the process. A trial
    renders and runs models in one process, so: render, then take an optimizer step, in a fresh
    interpreter (without render's triton-first loading this exits with SIGSEGV)."""
    import subprocess
    import sys

    code = (
        "import numpy as np, torch\n"
        "from pipeline.world.render import render_views\n"
        "from pipeline.world.surface import sample_balls\n"
        "render_views(sample_balls([(2, 2, 0)], np.random.default_rng(0), per_ball=300), ('iso',), 64,"
        " backend='pyrender')\n"
        "w = torch.nn.Parameter(torch.ones(3)); opt = torch.optim.Adam([w]); (w ** 2).sum().backward(); opt.step()\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]
