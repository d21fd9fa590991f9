"""Mesh pickling, the content hash, the on-disk curvature cache and atomic writes."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh

from torch_arelief.atomic import atomic_write, clean_temporaries
from torch_arelief.geometry.cache import cached_principal_curvatures, curvature_cache_path, default_cache_dir
from torch_arelief.geometry.mesh import Mesh


def _sphere(subdivisions: int = 4, radius: float = 1.0) -> Mesh:
    s = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return Mesh(s.vertices, s.faces, name="sphere")


def test_content_hash_follows_geometry_not_name():
    a, b = _sphere(), _sphere()
    b.name = "other"
    assert a.content_hash == b.content_hash
    assert a.content_hash != _sphere(radius=2.0).content_hash
    flipped = Mesh(a.vertices, a.faces[:, ::-1])
    assert flipped.content_hash != a.content_hash


@pytest.mark.gl
def test_rendered_mesh_pickles_without_gl_buffers():
    from torch_arelief import Camera, GLRasterizer, principal_curvatures

    m = _sphere()
    with GLRasterizer((16, 16)) as raster:
        raster(m, Camera.fit(m), curvature=principal_curvatures(m))
        assert any(k.startswith("gl_buffers:") for k in m.cache)
        m2 = pickle.loads(pickle.dumps(m))
    assert not any(k.startswith("gl_buffers:") for k in m2.cache)
    assert "principal_curvatures:r5" in m2.cache  # the numeric cache travels
    np.testing.assert_array_equal(m2.vertices, m.vertices)


def test_curvature_cache_round_trip(tmp_path):
    pc, hit = cached_principal_curvatures(_sphere(), tmp_path)
    assert not hit
    path = curvature_cache_path(_sphere(), tmp_path)
    assert path.is_file()
    fresh = _sphere()
    pc2, hit = cached_principal_curvatures(fresh, tmp_path)
    assert hit
    np.testing.assert_array_equal(pc.k1, pc2.k1)
    np.testing.assert_array_equal(pc.bad, pc2.bad)
    assert fresh.cache["principal_curvatures:r5"] is pc2  # the rasterizer will not recompute
    # a sphere of radius 1 is a cap: the cache holds real curvature, not zeros
    assert abs(float(pc2.k1.mean()) - 1.0) < 0.05


def test_corrupt_cache_entry_is_recomputed(tmp_path):
    path = curvature_cache_path(_sphere(), tmp_path)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an npz")
    pc, hit = cached_principal_curvatures(_sphere(), tmp_path)
    assert not hit and abs(float(pc.k1.mean()) - 1.0) < 0.05
    _, hit = cached_principal_curvatures(_sphere(), tmp_path)
    assert hit


def test_default_cache_dir_honours_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("ARELIEF_CACHE", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"


def test_atomic_write_keeps_old_file_when_block_fails(tmp_path):
    out = tmp_path / "x.txt"
    out.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_write(out) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert out.read_text() == "old"
    assert list(tmp_path.iterdir()) == [out]


def test_atomic_write_survives_sigkill_mid_write(tmp_path):
    out = tmp_path / "big.bin"
    out.write_bytes(b"old")
    code = textwrap.dedent(f"""
        import os, signal
        from torch_arelief.atomic import atomic_write
        with atomic_write({str(out)!r}) as tmp:
            with open(tmp, "wb") as fh:
                fh.write(b"x" * 1000)
                fh.flush()
                os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", code], env=os.environ.copy())
    assert proc.returncode == -9
    assert out.read_bytes() == b"old"
    assert clean_temporaries(tmp_path) == 1
    assert list(tmp_path.iterdir()) == [out]
