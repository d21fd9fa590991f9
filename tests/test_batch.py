"""``arelief batch``: every (mesh, view, style) rendered, failures recorded, resume after SIGKILL,
local == Ray byte for byte, BatchDataset reads back what was rendered, bad input fails before work.

Rendering runs spawn worker processes (and one module-scoped local Ray with 2 CPUs), which is
slow to start; the tests share a few runs through module-scoped fixtures.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_arelief.batch import BatchConfig, BatchDataset, ViewSampler, discover_meshes, parse_cameras, run_batch
from torch_arelief.cli import main
from torch_arelief.errors import AReliefError, ParameterError

ROOT = Path(__file__).resolve().parents[1]
SIZE = (48, 64)  # (H, W): small, non-square
STYLES = ("cel", "descriptor", "xtoon")
VIEWS = 3


def _meshes(folder: Path, n_extra: int = 0) -> list[Path]:
    """Three small meshes in three formats (one in a sub-folder) and one broken file."""
    import trimesh

    (folder / "sub").mkdir(parents=True, exist_ok=True)
    paths = [folder / "sphere.obj", folder / "sub" / "torus.ply", folder / "capsule.stl"]
    trimesh.creation.icosphere(subdivisions=2).export(paths[0])
    trimesh.creation.torus(1.0, 0.35, major_sections=32, minor_sections=16).export(paths[1])
    trimesh.creation.capsule(height=1.0, radius=0.5, count=[16, 16]).export(paths[2])
    for i in range(n_extra):
        p = folder / f"box{i}.off"
        trimesh.creation.box(extents=(1.0, 0.5 + 0.1 * i, 0.7)).export(p)
        paths.append(p)
    (folder / "broken.obj").write_text("v 0 0 0\nf 1 2 3\nnot a mesh\n")
    (folder / "notes.md").write_text("not a mesh format: never picked up\n")
    return paths


def _config(**kw) -> BatchConfig:
    base = dict(styles=STYLES, size=SIZE, views=VIEWS, seed=3, gbuffers=True)
    base.update(kw)
    return BatchConfig(**base)


def _expected_files(out: Path, manifest: list[dict]) -> set[Path]:
    files = set()
    for r in manifest:
        if r["kind"] == "item":
            files.update(out / p for p in r["images"].values())
            files.add(out / r["gbuffer"])
    return files


def _manifest(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines() if line.strip()]


def _outputs_on_disk(out: Path) -> set[Path]:
    return {p for sub in ("images", "gbuffers") for p in (out / sub).rglob("*") if p.is_file()}


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("curvature-cache")


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory, cache_dir: Path) -> dict:
    """One CLI run over the folder: 3 meshes x 3 views x 3 styles + G-buffers, and a broken file."""
    from torch_arelief.cli import main as cli_main

    # Only gl-marked tests use this fixture: where no EGL context can be made they are skipped
    # (conftest) before it runs.
    root = tmp_path_factory.mktemp("batch")
    meshes = _meshes(root / "in")
    out = root / "out"
    buf_out, buf_err = io.StringIO(), io.StringIO()
    import contextlib

    with contextlib.redirect_stdout(buf_out), contextlib.redirect_stderr(buf_err):
        code = cli_main(
            [
                "batch",
                str(root / "in"),
                "-o",
                str(out),
                "--styles",
                ",".join(STYLES),
                "--views",
                str(VIEWS),
                "--size",
                f"{SIZE[1]}x{SIZE[0]}",
                "--seed",
                "3",
                "--gbuffers",
                "--workers",
                "2",
                "--cache-dir",
                str(cache_dir),
                "--progress",
                "log",
            ]
        )
    return {
        "root": root,
        "in": root / "in",
        "out": out,
        "meshes": meshes,
        "code": code,
        "stdout": buf_out.getvalue(),
        "stderr": buf_err.getvalue(),
    }


# ------------------------------------------------------------------ a whole run
@pytest.mark.gl
def test_renders_every_item_and_records_the_broken_file(local_run: dict) -> None:
    out = local_run["out"]
    assert local_run["code"] == 0, local_run["stderr"]
    summary = local_run["stdout"].strip().splitlines()[-1]
    assert summary.startswith("batch: 9 items rendered (3 meshes, 27 images)") and "1 mesh failed" in summary
    assert "broken.obj" in local_run["stdout"]
    assert "items/s" in local_run["stderr"]  # plain log lines, no terminal here
    man = _manifest(out)
    items = [r for r in man if r["kind"] == "item"]
    failures = [r for r in man if r["kind"] == "failure"]
    assert len(items) == 3 * VIEWS
    assert {(Path(r["mesh"]["path"]).name, r["view"]) for r in items} == {
        (m.name, v) for m in local_run["meshes"] for v in range(VIEWS)
    }
    assert len(failures) == 1 and failures[0]["mesh"]["path"].endswith("broken.obj")
    assert failures[0]["error"]["type"] == "MeshError" and "broken.obj" in failures[0]["error"]["message"]
    from PIL import Image

    for r in items:
        assert set(r["images"]) == set(STYLES)
        for style, rel in r["images"].items():
            with Image.open(out / rel) as im:
                assert im.size == (SIZE[1], SIZE[0]) and im.mode in ("L", "RGB")
            assert r["styles"][style]["scale"] > 0 and r["styles"][style]["sigma"] == 2.0
        assert r["mesh"]["content_hash"] and len(r["mesh"]["content_hash"]) == 64
        assert r["version"] and r["timings"]["mesh_total_s"] > 0
        assert abs(np.linalg.norm(r["light"]["direction"]) - 1) < 1e-9
        assert {"eye", "target", "up", "fov_y", "near", "far", "yaw", "pitch", "distance"} <= set(r["camera"])
    assert _outputs_on_disk(out) == _expected_files(out, man)
    # Views are drawn per mesh from the seed: distinct views, and the same ranges as the sampler.
    s = ViewSampler()
    for r in items:
        c = r["camera"]
        assert s.pitch[0] <= c["pitch"] <= s.pitch[1] and s.distance[0] <= c["distance"] <= s.distance[1]
    assert len({r["camera"]["yaw"] for r in items}) == len(items)


@pytest.mark.gl
def test_rerun_skips_everything_and_strict_fails_on_the_recorded_failure(
    local_run: dict, cache_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = local_run["out"]
    before = {p: p.stat().st_mtime_ns for p in _outputs_on_disk(out)}
    code = main(
        [
            "batch",
            str(local_run["in"]),
            "-o",
            str(out),
            "--styles",
            ",".join(STYLES),
            "--views",
            str(VIEWS),
            "--size",
            f"{SIZE[1]}x{SIZE[0]}",
            "--seed",
            "3",
            "--gbuffers",
            "--strict",
            "--cache-dir",
            str(cache_dir),
            "--progress",
            "bar",
        ]
    )
    captured = capsys.readouterr()
    assert code == 1  # --strict: the broken mesh fails the exit code
    assert "0 items rendered" in captured.out and "9 already done" in captured.out
    assert "item" in captured.err  # the tqdm bar was drawn
    assert {p: p.stat().st_mtime_ns for p in _outputs_on_disk(out)} == before  # nothing redone
    # Other settings in the same folder: refused before any work, unless --overwrite.
    code = main(["batch", str(local_run["in"]), "-o", str(out), "--styles", "cel", "--size", "64x48"])
    assert code == 2 and "other settings" in capsys.readouterr().err


@pytest.mark.gl
def test_curvature_is_cached_on_disk_by_content_hash(local_run: dict, cache_dir: Path) -> None:
    from torch_arelief.geometry.cache import curvature_cache_path
    from torch_arelief.geometry.mesh import load_mesh

    for path in local_run["meshes"]:
        rec = json.loads(next((local_run["out"] / "records").glob(f"{path.stem}-*.json")).read_text())
        assert rec["timings"]["curvature_cached"] is False  # a fresh cache: computed, then stored
        mesh = load_mesh(path)
        assert mesh.content_hash == rec["mesh"]["content_hash"]
        assert curvature_cache_path(mesh, cache_dir).is_file()


@pytest.mark.gl
def test_batch_dataset_yields_the_rendered_tensors(local_run: dict) -> None:
    from torch_arelief.gbuffer import GBuffer
    from torch_arelief.geometry.curvature import principal_curvatures
    from torch_arelief.geometry.mesh import load_mesh
    from torch_arelief.imageio import to_uint8
    from torch_arelief.pipeline import build_shader
    from torch_arelief.render.camera import Camera, Light
    from torch_arelief.render.rasterizer import GLRasterizer

    out = local_run["out"]
    ds = BatchDataset(out)
    assert len(ds) == 3 * VIEWS and len(ds.failures) == 1 and ds.styles == STYLES and ds.gbuffer
    loader = torch.utils.data.DataLoader(ds, batch_size=4)
    batch = next(iter(loader))
    assert batch["images"]["descriptor"].shape == (4, 3, *SIZE) and batch["gbuffer"]["normal"].shape == (4, 3, *SIZE)
    assert batch["light"].shape == (4, 3) and len(batch["id"]) == 4

    # Re-render one item in this process from its manifest record alone: the same picture.
    k = next(i for i, r in enumerate(ds.records) if r["mesh"]["path"].endswith("torus.ply"))
    rec, sample = ds.records[k], ds[k]
    cam = rec["camera"]
    camera = Camera.look_at(
        cam["eye"],
        cam["target"],
        cam["up"],
        fov_y=cam["fov_y"],
        near=cam["near"],
        far=cam["far"],
        projection=cam["projection"],
        ortho_height=cam["ortho_height"],
    )
    mesh = load_mesh(rec["mesh"]["path"])
    with GLRasterizer(SIZE) as raster:
        gb = raster(mesh, camera, curvature=principal_curvatures(mesh))
    for name in ("normal", "convexity", "depth", "position", "mask"):
        torch.testing.assert_close(sample["gbuffer"][name], getattr(gb, name)[0], atol=1e-5, rtol=1e-5)
    for style in STYLES:
        p = rec["styles"][style]
        light = Light.from_angles(*p["light"]) if "light" in p else None
        shader = build_shader(style, arm=p["arm"], sigma=p["sigma"], scale=p["scale"], light=light)
        with torch.no_grad():
            u8 = to_uint8(shader(gb))
        expected = torch.from_numpy(u8[..., None] if u8.ndim == 2 else u8).permute(2, 0, 1).float() / 255
        got = sample["images"][style]
        assert got.shape == expected.shape
        assert (got - expected).abs().max() <= 1 / 255 + 1e-6
        assert (got == expected).float().mean() > 0.99
    # The .npz is what `arelief gbuffer` writes: same arrays, and its reader takes it.
    ref = GBuffer.save(gb, local_run["root"] / "ref.npz")
    with np.load(ref) as a, np.load(out / rec["gbuffer"]) as b:
        assert sorted(a.files) == sorted(b.files)
        for f in a.files:
            assert a[f].shape == b[f].shape and a[f].dtype == b[f].dtype == np.float32
    assert GBuffer.load(out / rec["gbuffer"]).normal.shape == (1, 3, *SIZE)
    with pytest.raises(ParameterError, match="no \\['lambert'\\] images"):
        BatchDataset(out, styles=["lambert"])


# ------------------------------------------------------------------- SIGKILL
def _records(out: Path) -> list[Path]:
    """The finished records: a kill inside an atomic write leaves a hidden ``.name.tmp-*.json``
    beside them (pathlib's glob lists hidden files), which is not one."""
    return [p for p in (out / "records").glob("*.json") if not p.name.startswith(".")]


@pytest.mark.gl
def test_sigkill_then_resume_gives_exactly_the_expected_outputs(
    local_run: dict, tmp_path: Path, cache_dir: Path
) -> None:
    meshes = _meshes(tmp_path / "in", n_extra=5)
    out = tmp_path / "out"
    args = [
        "batch",
        str(tmp_path / "in"),
        "-o",
        str(out),
        "--styles",
        ",".join(STYLES),
        "--views",
        str(VIEWS),
        "--size",
        f"{SIZE[1]}x{SIZE[0]}",
        "--seed",
        "3",
        "--gbuffers",
        "--workers",
        "1",
        "--cache-dir",
        str(cache_dir),
        "--progress",
        "none",
    ]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen(
        [sys.executable, "-m", "torch_arelief.cli", *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    deadline = time.monotonic() + 240  # worker start-up is slow on a loaded machine
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if len(_records(out)) >= 2:
                break
            time.sleep(0.01)
        assert proc.poll() is None, f"the run ended before it could be killed: {proc.stderr.read().decode()}"
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its worker, mid-run
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
        proc.stderr.close()
    done_before = {p.stem for p in _records(out)}
    assert 2 <= len(done_before) < len(meshes) + 1
    # What a kill inside a write leaves: a temporary; it must be swept, never listed.
    (out / "images" / ".v000_cel.tmp-1-dead.png").parent.mkdir(parents=True, exist_ok=True)
    (out / "images" / ".v000_cel.tmp-1-dead.png").write_bytes(b"\x89PNG partial")

    cfg = _config(cache_dir=str(cache_dir))
    summary = run_batch([tmp_path / "in"], out, cfg, workers=1, progress="none")
    assert summary.skipped_meshes == len(done_before)
    ok_before = {n for n in done_before if json.loads((out / "records" / f"{n}.json").read_text())["status"] == "ok"}
    assert summary.rendered_meshes == len(meshes) - len(ok_before) and len(summary.failed) == 1
    man = _manifest(out)
    items = [r for r in man if r["kind"] == "item"]
    assert len(items) == len(meshes) * VIEWS and len({r["id"] for r in items}) == len(items)
    assert sum(r["kind"] == "failure" for r in man) == 1
    assert _outputs_on_disk(out) == _expected_files(out, man)  # nothing partial, nothing extra
    assert not [p for p in out.rglob(".*tmp-*")]
    from PIL import Image

    for p in _expected_files(out, man):
        if p.suffix == ".png":
            with Image.open(p) as im:
                im.load()
        else:
            with np.load(p) as z:
                assert z["normal"].shape == (1, 3, *SIZE)
    # The second pass over the same geometry takes the curvature from the disk cache.
    for r in items:
        if Path(r["mesh"]["path"]).name in {m.name for m in local_run["meshes"]}:
            assert r["timings"]["curvature_cached"] is True
    # The killed-and-resumed folder holds the same pictures as an uninterrupted run.
    ref = {
        (Path(r["mesh"]["path"]).name, r["view"], s): (local_run["out"] / p).read_bytes()
        for r in _manifest(local_run["out"])
        if r["kind"] == "item"
        for s, p in r["images"].items()
    }
    for r in items:
        for s, p in r["images"].items():
            key = (Path(r["mesh"]["path"]).name, r["view"], s)
            if key in ref:
                assert (out / p).read_bytes() == ref[key]

    # --overwrite redoes everything (and empties what the batch owns first).
    (out / "images" / "stale.png").write_bytes(b"old")
    summary = run_batch([meshes[0]], out, cfg, workers=1, overwrite=True, progress="none")
    assert summary.rendered_items == VIEWS and summary.skipped_items == 0
    assert not (out / "images" / "stale.png").exists()
    assert len(_manifest(out)) == VIEWS


# ------------------------------------------------------------------------ Ray
@pytest.fixture(scope="module")
def local_ray():
    try:
        import ray
    except ImportError as exc:
        pytest.skip(f"ray is not installed (pip install 'torch_arelief[ray]'): {exc}")
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": {"PYTHONPATH": path}})
    yield ray
    ray.shutdown()


@pytest.mark.gl
def test_ray_outputs_equal_the_local_ones_byte_for_byte(
    local_run: dict, local_ray, tmp_path: Path, cache_dir: Path
) -> None:
    out = tmp_path / "ray"
    summary = run_batch([local_run["in"]], out, _config(cache_dir=str(cache_dir)), ray=True, workers=2, progress="none")
    assert summary.backend == "ray" and summary.rendered_items == 3 * VIEWS and len(summary.failed) == 1
    local, remote = _manifest(local_run["out"]), _manifest(out)
    assert [r["id"] for r in local] == [r["id"] for r in remote]
    for a, b in zip(local, remote):
        if a["kind"] == "failure":
            assert a["error"] == b["error"]
            continue
        assert a["camera"] == b["camera"] and a["light"] == b["light"] and a["styles"] == b["styles"]
        assert a["mesh"]["content_hash"] == b["mesh"]["content_hash"]
        for s in STYLES:
            assert (local_run["out"] / a["images"][s]).read_bytes() == (out / b["images"][s]).read_bytes()
        with np.load(local_run["out"] / a["gbuffer"]) as za, np.load(out / b["gbuffer"]) as zb:
            for f in za.files:
                assert np.array_equal(za[f], zb[f])
    assert summary.workers == 2


# ------------------------------------------------------------------ bad input
def _fails_before_work(capsys, out: Path, *argv: str) -> str:
    code = main(["batch", *argv, "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and err.startswith("arelief batch: error:")
    assert not (out / "records").exists() and not (out / "images").exists()
    return err


def test_bad_inputs_fail_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "in"
    good.mkdir()
    import trimesh

    trimesh.creation.icosphere(subdivisions=1).export(good / "s.obj")
    out = tmp_path / "out"
    assert "expected at least one mesh file" in _fails_before_work(capsys, out)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.md").write_text("no meshes here")
    assert "holds no mesh files" in _fails_before_work(capsys, out, str(empty))
    assert "no such file or folder" in _fails_before_work(capsys, out, str(tmp_path / "missing.obj"))
    (tmp_path / "list.txt").write_text("# nothing\n\n")
    assert "list of paths is empty" in _fails_before_work(capsys, out, str(tmp_path / "list.txt"))
    err = _fails_before_work(capsys, out, str(good), "--styles", "cel,bogus")
    assert "unknown style 'bogus'" in err and "xtoon" in err
    assert "arm" in _fails_before_work(capsys, out, str(good), "--arm", "no-such-preset")
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    assert "cannot be written" in _fails_before_work(capsys, blocker / "out", str(good))
    if hasattr(os, "geteuid") and os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert "cannot be written" in _fails_before_work(capsys, locked / "out", str(good))
    bad_json = tmp_path / "cams.json"
    bad_json.write_text('[{"yaw": 10,}]')
    assert "not valid JSON" in _fails_before_work(capsys, out, str(good), "--cameras", str(bad_json))
    bad_json.write_text('[{"yaw": "ten"}]')
    assert "camera 0.yaw: expected a finite number" in _fails_before_work(
        capsys, out, str(good), "--cameras", str(bad_json)
    )
    assert "no such file" in _fails_before_work(capsys, out, str(good), "--cameras", str(tmp_path / "none.json"))


@pytest.mark.parametrize(
    "data, message",
    [
        ([], "non-empty JSON list"),
        ({"views": []}, "non-empty JSON list"),
        ([3], "expected a JSON object"),
        ([{"yaw": 1, "zoom": 2}], "unknown keys \\['zoom'\\]"),
        ([{"distance": 0}], "distance: expected a number > 0"),
        ([{"eye": [0, 0, 3]}], "needs both 'eye' and 'target'"),
        ([{"eye": [0, 0, 3], "target": [0, 0, 3]}], "eye sits on the target"),
        ([{"eye": [0, 0], "target": [0, 0, 0]}], "eye: expected a list of 3 numbers"),
        ([{"light": [1]}], "light: expected a list of 2 numbers"),
        ([{"fov_y": 200}], "fov_y: expected degrees in \\(0, 180\\)"),
    ],
)
def test_malformed_cameras_are_named(data, message) -> None:
    with pytest.raises(ParameterError, match=message):
        parse_cameras(data, "cams.json")


def test_cameras_parse_and_a_manifest_camera_round_trips() -> None:
    specs = parse_cameras(
        {"cameras": [{"yaw": 30, "pitch": 10, "light": [0, 90]}, {"eye": [0, 0, 4], "target": [0, 0, 0], "fov_y": 30}]}
    )
    assert specs[0].yaw == 30 and specs[0].pitch == 10 and specs[0].distance == 1 and specs[0].light == (0, 90)
    cam = specs[1].camera(None, (32, 32))
    assert cam.eye.tolist() == [0, 0, 4] and cam.fov_y == 30
    # A manifest's camera record is a valid camera file entry giving the same camera.
    import trimesh

    from torch_arelief.geometry.mesh import Mesh

    s = trimesh.creation.icosphere(subdivisions=1)
    mesh = Mesh(s.vertices, s.faces)
    spec = ViewSampler().draw(1, seed=5, key="ab" * 32)[0]
    cam = spec.camera(mesh, (32, 48))
    back = parse_cameras([json.loads(json.dumps(spec.record(cam)))])[0].camera(mesh, (32, 48))
    for k in ("eye", "target", "up"):
        assert np.array_equal(getattr(back, k), getattr(cam, k))
    assert (back.near, back.far, back.fov_y) == (cam.near, cam.far, cam.fov_y)
    # the distance factor moves the eye along the view axis and keeps the sphere inside near..far
    assert abs(cam.distance / spec.camera(mesh, (32, 48)).distance - 1) < 1e-12
    far = type(spec)(yaw=spec.yaw, pitch=spec.pitch, distance=2.0).camera(mesh, (32, 48))
    near = type(spec)(yaw=spec.yaw, pitch=spec.pitch, distance=1.0).camera(mesh, (32, 48))
    assert abs(far.distance / near.distance - 2) < 1e-9
    assert far.near < far.distance - 1.0 < far.distance + 1.0 < far.far


def test_views_depend_only_on_seed_and_mesh() -> None:
    s = ViewSampler()
    a, b = s.draw(4, 1, "ff" * 32), s.draw(4, 1, "ff" * 32)
    assert a == b
    assert s.draw(4, 2, "ff" * 32) != a and s.draw(4, 1, "ee" * 32) != a
    assert s.draw(2, 1, "ff" * 32) == a[:2]  # more views extend, never reshuffle
    for v in a:
        assert 0 <= v.yaw < 360 and -20 <= v.pitch <= 60 and 1 <= v.distance <= 1.4


def test_discovery_formats_lists_and_order(tmp_path: Path) -> None:
    paths = _meshes(tmp_path / "in")
    (tmp_path / "in" / ".hidden.obj").write_text("v 0 0 0")
    (tmp_path / "in" / "out").mkdir()
    (tmp_path / "in" / "out" / "old.obj").write_text("v 0 0 0")
    (tmp_path / "list.txt").write_text(f"# a list\nin/capsule.stl\n{paths[0]}\nin/sub\n")
    tasks = discover_meshes([tmp_path / "list.txt", tmp_path / "in"], exclude=tmp_path / "in" / "out")
    names = [Path(t.path).name for t in tasks]
    # list first (in its order, the listed folder searched), then the folder's remaining files, each once;
    # the excluded folder (the batch's OUT) is never searched, hidden files never.
    assert names == ["capsule.stl", "sphere.obj", "torus.ply", "broken.obj"]
    assert len({t.id for t in tasks}) == len(tasks) and [t.index for t in tasks] == list(range(4))
    with pytest.raises(ParameterError, match="not a mesh file"):
        discover_meshes([tmp_path / "in" / "notes.md"])


def test_config_is_validated() -> None:
    with pytest.raises(ParameterError, match="--views"):
        BatchConfig(views=0).validate()
    with pytest.raises(ParameterError, match="listed twice"):
        BatchConfig(styles=("cel", "cel")).validate()
    with pytest.raises(ParameterError, match="not rendered"):
        BatchConfig(styles=("cel",), arms=(("xtoon", "relief"),)).validate()
    with pytest.raises(AReliefError):
        BatchConfig(size=(0, 4)).validate()
    with pytest.raises(ParameterError, match="--workers"):
        run_batch(["x.obj"], "out", BatchConfig(), workers=0)
