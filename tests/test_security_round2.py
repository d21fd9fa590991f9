"""Issue #30: security and reliability, round 2 (one test or more per class)."""
from __future__ import annotations

import os
import pickle
from pathlib import Path

import pytest
import torch

from torch_arelief.errors import CheckpointError


# ---------------------------------------------------------------- 1. checkpoints run no code
class _Payload:
    def __init__(self, target: str) -> None:
        self.target = target

    def __reduce__(self):  # type: ignore[override]
        return (Path.write_text, (Path(self.target), "pwned"))


def test_hostile_checkpoint_runs_nothing(tmp_path: Path) -> None:
    from torch_arelief.train.checkpoint import load_checkpoint

    target = tmp_path / "pwned.txt"
    ck = tmp_path / "checkpoint.pt"
    torch.save({"format": 1, "evil": _Payload(str(target))}, ck)
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(ck)
    assert not target.exists()


def test_raw_pickle_checkpoint_runs_nothing(tmp_path: Path) -> None:
    from torch_arelief.train.checkpoint import load_checkpoint

    target = tmp_path / "pwned.txt"
    ck = tmp_path / "checkpoint.pt"
    ck.write_bytes(pickle.dumps(_Payload(str(target))))
    with pytest.raises(CheckpointError):
        load_checkpoint(ck)
    assert not target.exists()


def test_checkpoint_round_trips_rng_states(tmp_path: Path) -> None:
    import random

    import numpy as np

    from torch_arelief.train import loop
    from torch_arelief.train.checkpoint import load_checkpoint, save_checkpoint

    state = loop._rng_state()
    save_checkpoint(tmp_path / "c.pt", {"rng": [state], "step": 3}, {"a": 1})
    a = (torch.rand(1).item(), np.random.rand(), random.random())
    ck = load_checkpoint(tmp_path / "c.pt", {"a": 1})
    loop._set_rng_state(ck["rng"][0])
    assert (torch.rand(1).item(), np.random.rand(), random.random()) == a


# ---------------------------------------------------------------- 2. compressed mesh bombs
def _bomb_bytes(n: int = 4 << 20) -> bytes:
    return b"ply\nformat ascii 1.0\nelement vertex 3\n" + b"0" * n


@pytest.mark.parametrize("name", ["bomb.ply.bz2", "bomb.tar.gz", "bomb.zip", "bomb.obj.gz", "bomb.tar.bz2"])
def test_mesh_archives_are_refused(tmp_path: Path, name: str) -> None:
    import bz2
    import gzip
    import io
    import tarfile
    import zipfile

    from torch_arelief.errors import MeshError
    from torch_arelief.geometry.mesh import load_mesh

    p = tmp_path / name
    payload = _bomb_bytes()
    if name.endswith(".tar.gz") or name.endswith(".tar.bz2"):
        mode = "w:gz" if name.endswith("gz") else "w:bz2"
        with tarfile.open(p, mode) as tf:
            info = tarfile.TarInfo("bomb.ply")
            info.size = len(payload)
            tf.addfile(info, io.BytesIO(payload))
    elif name.endswith(".zip"):
        with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("bomb.ply", payload)
    elif name.endswith(".bz2"):
        p.write_bytes(bz2.compress(payload))
    else:
        p.write_bytes(gzip.compress(payload))
    assert p.stat().st_size < 64 << 10
    with pytest.raises(MeshError, match="compressed archive"):
        load_mesh(p)


def test_batch_folder_search_skips_archives(tmp_path: Path) -> None:
    import bz2

    from torch_arelief.batch.inputs import discover_meshes, mesh_extensions

    (tmp_path / "bomb.ply.bz2").write_bytes(bz2.compress(_bomb_bytes()))
    (tmp_path / "a.zip").write_bytes(b"PK")
    (tmp_path / "ok.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert not {"zip", "bz2", "tar.gz", "tar.bz2"} & set(mesh_extensions())
    tasks = discover_meshes([tmp_path])
    assert [Path(t.path).name for t in tasks] == ["ok.obj"]


# ---------------------------------------------------------------- Latin-1 PLY header, UTF-8 BOM OBJ
_TET_V = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
_TET_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


@pytest.mark.parametrize("binary", [False, True])
def test_ply_with_latin1_comment_loads(tmp_path: Path, binary: bool) -> None:
    import struct

    from torch_arelief.geometry.mesh import load_mesh

    fmt = "binary_little_endian" if binary else "ascii"
    head = (f"ply\nformat {fmt} 1.0\ncomment caf\xe9 Ren\xe9\nelement vertex 4\nproperty float x\n"
            "property float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\n"
            "end_header\n").encode("latin-1")
    if binary:
        body = b"".join(struct.pack("<3f", *v) for v in _TET_V)
        body += b"".join(struct.pack("<B3i", 3, *f) for f in _TET_F)
    else:
        body = ("".join(f"{x} {y} {z}\n" for x, y, z in _TET_V)
                + "".join(f"3 {a} {b} {c}\n" for a, b, c in _TET_F)).encode()
    p = tmp_path / "latin1.ply"
    p.write_bytes(head + body)
    m = load_mesh(p)
    assert m.num_vertices == 4 and m.num_faces == 4


def test_obj_with_utf8_bom_loads(tmp_path: Path) -> None:
    from torch_arelief.geometry.mesh import load_mesh

    text = "".join(f"v {x} {y} {z}\n" for x, y, z in _TET_V) + "".join(
        f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in _TET_F)
    p = tmp_path / "bom.obj"
    p.write_bytes(b"\xef\xbb\xbf" + text.encode())
    m = load_mesh(p)
    assert m.num_vertices == 4 and m.num_faces == 4
