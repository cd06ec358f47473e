"""particles_to_mesh: a sphere of particles gives a sphere of the right size, wound outward."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.world.surface import mesh_volume, particles_to_mesh, taubin_smooth, vertex_normals


def ball(rng, centre, radius, n) -> np.ndarray:
    """(n, 3) float32 points uniform inside a sphere."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return (np.asarray(centre) + d * radius * rng.random((n, 1)) ** (1 / 3)).astype(np.float32)


@pytest.mark.parametrize("n", [3000, 12000])
def test_sphere_radius_and_volume(rng, n):
    c, R = np.array([0.0, 0.0, 0.03]), 0.012
    v, f = particles_to_mesh(ball(rng, c, R, n), floor_z=None)
    assert v.dtype == np.float32 and f.dtype == np.int32 and v.shape[1] == 3 and f.shape[1] == 3
    r = np.linalg.norm(v - c, axis=1)
    assert abs(r.mean() - R) / R < 0.04
    assert r.std() < 0.12 * R
    vol = mesh_volume(v, f)
    assert abs(vol - 4 / 3 * np.pi * R**3) / (4 / 3 * np.pi * R**3) < 0.10


def test_faces_wound_outward(rng):
    c = np.array([0.01, -0.01, 0.02])
    v, f = particles_to_mesh(ball(rng, c, 0.01, 4000), floor_z=None)
    n = vertex_normals(v, f)
    outward = np.einsum("ij,ij->i", n, v - c) > 0
    assert outward.mean() > 0.98
    assert mesh_volume(v, f) > 0


def test_mesh_is_closed(rng):
    v, f = particles_to_mesh(ball(rng, (0, 0, 0.03), 0.01, 3000), floor_z=None)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()  # every edge shared by exactly two triangles


def test_floor_clamps_below_table(rng):
    v, _ = particles_to_mesh(ball(rng, (0, 0, 0.0075), 0.0075, 2000))
    assert v[:, 2].min() >= 0.0


@pytest.mark.parametrize("n", [1, 3, 20])
def test_few_particles_give_small_blobs(rng, n):
    p = ball(rng, (0, 0, 0.02), 0.004, n)
    v, f = particles_to_mesh(p)
    assert len(f) > 0
    assert np.linalg.norm(v - p.mean(0), axis=1).max() < 0.015


def test_empty_and_bad_input_raise():
    with pytest.raises(InputError, match="empty"):
        particles_to_mesh(np.zeros((0, 3), np.float32))
    with pytest.raises(InputError, match=r"\(P, 3\)"):
        particles_to_mesh(np.zeros((5, 2)))
    with pytest.raises(InputError, match="NaN"):
        particles_to_mesh(np.array([[0.0, 0.0, np.nan]]))


def test_taubin_keeps_size_laplacian_would_shrink(rng):
    v, f = particles_to_mesh(ball(rng, (0, 0, 0), 0.01, 3000), smooth_iterations=0, floor_z=None)
    vol0 = mesh_volume(v, f)
    smoothed = taubin_smooth(v, f, iterations=20)
    shrunk = taubin_smooth(v, f, iterations=20, lam=0.5, mu=0.0)  # plain Laplacian
    assert abs(mesh_volume(smoothed, f) - vol0) / vol0 < 0.03
    assert mesh_volume(shrunk, f) < mesh_volume(smoothed, f)


def test_known_particle_volume_on_a_lattice_ball():
    """A 1.5 cm ball of lattice particles (as a simulator samples them) keeps its volume."""
    a, R = 0.0012, 0.0075
    g = np.arange(-0.01, 0.01 + 1e-9, a)
    X = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3)
    p = (X[np.linalg.norm(X, axis=1) < R] + [0, 0, 0.02]).astype(np.float32)
    v, f = particles_to_mesh(p, floor_z=None, particle_volume=a**3)
    assert abs(mesh_volume(v, f) / (4 / 3 * np.pi * R**3) - 1) < 0.08
    with pytest.raises(InputError, match="particle_volume"):
        particles_to_mesh(p, particle_volume=-1.0)


def test_escaped_particles_are_ignored(rng, caplog):
    p = np.concatenate([ball(rng, (0, 0, 0.02), 0.008, 2000), [[5.0, 0.0, 0.0]]]).astype(np.float32)
    v, _ = particles_to_mesh(p)
    assert np.abs(v).max() < 0.05
    assert any("outside the workspace" in r.getMessage() for r in caplog.records)
