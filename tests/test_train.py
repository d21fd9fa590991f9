"""Training through the layers: ARMs as network outputs, fit_arm, the data pipeline, DDP, resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import torch
from torch import nn

from torch_arelief import ARM, GBuffer
from torch_arelief.errors import ARMError, CheckpointError, ParameterError, ShapeError
from torch_arelief.styles.cel import CelShading
from torch_arelief.styles.counter import CounterShading
from torch_arelief.styles.exaggerated import ExaggeratedShading
from torch_arelief.styles.xtoon import XToonShading
from torch_arelief.train import fit as FIT

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
import _train_worker as W  # noqa: E402


# ------------------------------------------------------------------ helpers
def _sphere(b: int = 1, size: int = 16, dtype: torch.dtype = torch.float32) -> GBuffer:
    """A sphere-like normal image with a cap direction: a smooth, non-trivial view without GL."""
    y, x = torch.meshgrid(
        torch.linspace(-1, 1, size, dtype=dtype), torch.linspace(-1, 1, size, dtype=dtype), indexing="ij"
    )
    r2 = x * x + y * y
    m = (r2 < 0.85).to(dtype)
    n = torch.stack([x * 0.8, -y * 0.8, torch.sqrt((1 - 0.64 * r2).clamp_min(0.05))])
    n = n / n.norm(dim=0, keepdim=True) * m
    d = torch.stack([0.9 + 0.1 * x, 0.2 + 0.5 * y]) * m  # varying D so the lookup spans texels
    scale = torch.linspace(1.0, 1.3, b, dtype=dtype).view(b, 1, 1, 1)
    normal = n[None] * scale
    normal = normal / normal.norm(dim=1, keepdim=True).clamp_min(1e-12) * m
    return GBuffer.from_tensors(
        normal, convexity=d[None].expand(b, -1, -1, -1).clone(), mask=m[None, None].expand(b, 1, -1, -1).clone()
    )


def _symmetric(arm: ARM) -> ARM:
    t = arm.texture
    return ARM(torch.where(FIT._upper(t.shape[-1], t.device), FIT._mirror(t), t))


def _painted(size: int) -> ARM:
    """A known, non-trivial ARM: the relief preset with three soft painted blobs."""
    arm = ARM.preset("relief", size).paint((0.5, 0.0), 0.3, 0.2).paint((-0.4, -0.6), 0.3, 0.9)
    return _symmetric(arm.paint((0.3, -0.5), 0.25, 0.6))


# ----------------------------------------------------- 6. ARMs as net outputs
class _ArmNet(nn.Module):
    def __init__(self, channels: int = 1) -> None:
        super().__init__()
        self.conv = nn.Conv2d(1, channels, 3, padding=1)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.conv(z))


@pytest.mark.parametrize("style", ["cel", "xtoon", "counter", "exaggerated"])
def test_arm_of_a_network_output_keeps_its_graph(style: str) -> None:
    # Before this fix ARM(tensor) stored a detached copy: the output had requires_grad False.
    torch.manual_seed(0)
    net = _ArmNet()
    g = _sphere(b=2)
    tex = net(torch.rand(2, 1, 12, 12))  # per-sample ARMs (B, C, h, w)
    shader = {
        "cel": lambda: CelShading(ARM(tex)),
        "xtoon": lambda: XToonShading(ARM(tex)),
        "counter": lambda: CounterShading(ARM(tex), temperature=0.1),
        "exaggerated": lambda: ExaggeratedShading(ARM(tex), num_scales=2, source="image"),
    }[style]()
    out = shader(g)
    assert out.requires_grad
    out.mean().backward()
    assert net.conv.weight.grad is not None and float(net.conv.weight.grad.abs().sum()) > 0


def test_arm_single_network_texture_trains_cel() -> None:
    net = _ArmNet()
    out = CelShading(ARM(net(torch.rand(1, 1, 12, 12))[0]))(_sphere())
    out.sum().backward()
    assert float(net.conv.weight.grad.abs().sum()) > 0


def test_per_sample_arms_match_one_arm_per_item_on_the_fast_path() -> None:
    # No grad: the fused CPU kernel handles 3-D textures and must fall back for a batch of ARMs.
    g = _sphere(b=3)
    texs = torch.stack([ARM.preset(p, 16).texture for p in ("relief", "convexity", "features")])
    with torch.no_grad():
        batched = CelShading()(g, arm=ARM(texs))
        composed = torch.cat([CelShading()(g[i], arm=texs[i : i + 1]) for i in range(3)])  # (1, C, h, w): composed ops
        fused = torch.cat([CelShading(ARM(texs[i]))(g[i]) for i in range(3)])  # (C, h, w): the fused kernel
    torch.testing.assert_close(batched, composed, atol=1e-6, rtol=0)
    # The fused kernel agrees with the composed ops up to its own float32 rounding (tests/test_fast.py).
    torch.testing.assert_close(batched, fused, atol=1e-2, rtol=0)


def test_per_sample_arm_gradient_through_the_onnx_wrapper() -> None:
    from torch_arelief.onnx import _Exportable

    tex = torch.rand(2, 1, 8, 8, requires_grad=True)
    g = _sphere(b=2)
    wrapper = _Exportable(CelShading(), ("normal", "convexity", "mask"), arm_input=True, light_input=False)
    out = wrapper(g.normal, g.convexity, g.mask, tex)
    out.sum().backward()
    assert tex.grad is not None and float(tex.grad[0].abs().sum()) > 0 and float(tex.grad[1].abs().sum()) > 0


def test_editing_a_graph_or_batched_arm_is_refused() -> None:
    tex = torch.rand(1, 8, 8, requires_grad=True) * 1.0
    with pytest.raises(ARMError, match="graph"):
        ARM(tex).paint((0.0, 0.0), 0.2, 1.0)
    with pytest.raises(ARMError, match="batch"):
        ARM(torch.rand(2, 1, 8, 8)).fill(0.5)
    with pytest.raises(ARMError):
        ARM(torch.rand(2, 1, 8, 8) + 1.0)  # values out of [0, 1] in a per-sample ARM


# --------------------------------------------------------------- 1. fit_arm
def test_fitting_loss_gradients_reach_arm_normals_and_scale() -> None:
    g = _sphere(b=1, size=20)
    target = CelShading(ARM.preset("relief", 8))(g).detach()
    tex = ARM.preset("convexity", 8).texture.clone().requires_grad_(True)  # not flat: dr/dS != 0
    normal = g.normal.clone().requires_grad_(True)
    scale = torch.tensor(0.05, requires_grad=True)
    g2 = GBuffer.from_tensors(normal, convexity=g.convexity, mask=g.mask)
    FIT.arm_fit_loss(tex, g2, target, scale=scale, smoothness=1e-3).backward()
    for t in (tex, normal, scale):
        assert t.grad is not None and torch.isfinite(t.grad).all() and float(t.grad.abs().sum()) > 0


def test_fitting_loss_gradcheck_float64() -> None:
    g = _sphere(b=1, size=8, dtype=torch.float64)
    torch.manual_seed(0)
    target = torch.rand(1, 1, 8, 8, dtype=torch.float64)
    tex = (0.2 + 0.6 * torch.rand(1, 4, 4, dtype=torch.float64)).requires_grad_(True)
    normal = g.normal.clone().requires_grad_(True)
    scale = torch.tensor(0.3, dtype=torch.float64, requires_grad=True)

    def f(t: torch.Tensor, n: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        gb = GBuffer.from_tensors(n, convexity=g.convexity, mask=g.mask)
        return FIT.arm_fit_loss(t, gb, target, scale=s, smoothness=1e-2)

    assert torch.autograd.gradcheck(f, (tex, normal, scale), eps=1e-6, atol=1e-5)


def test_fit_arm_recovers_a_constant_without_gl() -> None:
    g = _sphere(b=2, size=24)
    target = CelShading(ARM.constant(0.3, 8))(g).detach()
    res = FIT.fit_arm(g, target, steps=150, size=8, progress=False)
    assert res.losses[-1] < res.losses[0] * 1e-3
    assert min(res.psnr) > 50
    assert res.coverage.any() and not res.coverage.all()
    assert float((res.arm.texture[0][res.coverage] - 0.3).abs().max()) < 5e-3


def test_fit_arm_bad_inputs() -> None:
    g = _sphere(b=1, size=16)
    good = torch.rand(1, 1, 16, 16)
    with pytest.raises(ShapeError, match="match gbuffers"):
        FIT.fit_arm(g, torch.rand(1, 1, 15, 16), steps=1, progress=False)
    with pytest.raises(ParameterError, match="empty"):
        FIT.fit_arm([], [], steps=1, progress=False)
    bad = good.clone()
    bad[0, 0, 3, 3] = float("nan")
    with pytest.raises(ParameterError, match="NaN"):
        FIT.fit_arm(g, bad, steps=1, progress=False)
    with pytest.raises(ShapeError, match="channels"):
        FIT.fit_arm(g, torch.rand(1, 3, 16, 16), steps=1, progress=False, channels=1)
    with pytest.raises(ShapeError, match="one target per"):
        FIT.fit_arm([g, g], [good], steps=1, progress=False)
    with pytest.raises(ParameterError, match="style"):
        FIT.fit_arm(g, good, style="nope", steps=1, progress=False)


@pytest.mark.gl
@pytest.mark.parametrize("style", ["cel", "xtoon", "xtoon-raw", "counter"])
def test_fit_arm_round_trip_builtin_scene(style: str) -> None:
    """Fit a painted ARM from a constant start on the built-in scene (small: 40^2, 16^2 texels).

    The issue's targets, scaled down: >= 50 dB on the training views, >= 45 dB on
    held-out views, covered-texel error <= 0.005.

    ``xtoon`` is X-Toon as it renders (``smooth_relief=True``: the detail is ``r`` at the
    screen scale), and what it must do is reproduce the pictures, on the training views and
    on views it never saw: the PSNRs. Its texels are not asked for: through the 1.5-pixel
    Gaussian a texel that only a thin band of pixels reaches is blurred with its neighbours'
    (a deconvolution; measured 0.058 mean error on the covered texels). The texel recovery is
    checked on ``xtoon-raw`` (``smooth_relief=False``, each pixel's detail its own texel's),
    fitted as a module.
    """
    from torch_arelief import Camera, GLRasterizer, builtin_scene, principal_curvatures
    from torch_arelief.pipeline import build_shader

    torch.manual_seed(0)
    mesh = builtin_scene(72)
    true = _painted(16)
    train = [(y, p) for y in (-30, 0, 30) for p in (35, 65)]
    held = [(15, 45), (-15, 55)]
    with GLRasterizer(40) as r:
        gtr = r(mesh, [Camera.fit(mesh, yaw=y, pitch=p) for y, p in train], curvature=principal_curvatures(mesh))
        ght = r(mesh, [Camera.fit(mesh, yaw=y, pitch=p) for y, p in held], curvature=principal_curvatures(mesh))
    # fit_arm's named "counter" is the paper's per-pixel formula (CounterShading(smoothing=0))
    kw: dict[str, Any] = {"temperature": 0.1} if style == "counter" else {}
    if style == "xtoon-raw":
        kw = {"smooth_relief": False}
    name = style.split("-")[0]
    with torch.no_grad():
        shader = build_shader(name, arm=true, **kw)
        if style == "counter":
            shader.smoothing = 0.0
        ttr, tht = shader(gtr), shader(ght)
    steps, lr = (450, 0.2) if style == "counter" else (150, 0.2)
    fitted_style: Any = shader if style == "xtoon-raw" else name
    res = FIT.fit_arm(gtr, ttr, style=fitted_style, steps=steps, lr=lr, size=16, progress=False)
    assert min(res.psnr) >= 50.0, res.psnr
    with torch.no_grad():
        fitted = build_shader(name, arm=res.arm, **kw)
        if style == "counter":
            fitted.smoothing = 0.0
        held_psnr = FIT.foreground_psnr(fitted(ght), tht, ght.mask)
    assert float(held_psnr.min()) >= 45.0, held_psnr
    cov = res.coverage
    assert int(cov.sum()) >= 20
    err = (res.arm.texture[0] - true.texture[0]).abs()[cov]
    if style != "xtoon":
        assert float(err.mean()) <= 0.005, float(err.mean())


def test_fit_arm_sensitivity_is_the_jacobians_absolute_column_sums() -> None:
    """Coverage weights each pixel by ``sum_q |d picture(q) / d r(p)|``: for X-Toon, which reads r
    at the screen scale, that is ``K^T |d raw / d r_s|``, not the gradient of the picture's sum
    (whose signs cancel at the terminator, where the toon's detail slope changes sign)."""
    g = _sphere(size=10, dtype=torch.float64)
    v = FIT._View(g, torch.zeros(1, 1, 10, 10, dtype=torch.float64), None, (0.6, 0.2, 0.77))
    kw: dict[str, Any] = {"background": 1.0, "temperature": 0.1, "toon": "detail"}
    shade, raw = FIT._shade_fn("xtoon", **kw), FIT._shade_fn("xtoon", **kw, raw=True)
    assert shade is not None and raw is not None
    tex = 0.1 + 0.8 * torch.rand(1, 8, 8, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    v.s = FIT.descriptor(g.normal, g.convexity, g.mask)
    r = FIT.arm_lookup(v.s, tex)
    jac = torch.autograd.functional.jacobian(lambda x: shade(v, x), r).reshape(100, 100)
    expect = jac.abs().sum(dim=0).reshape(1, 1, 10, 10)
    got = FIT._sensitivity(shade, v, tex, raw)
    torch.testing.assert_close(got, expect, atol=1e-12, rtol=0)
    signed = jac.sum(dim=0).abs().reshape(1, 1, 10, 10)
    assert float((expect - signed).max()) > 1e-3  # the shortcut would under-count: the test can tell


# ---------------------------------------------------------- 2. data pipeline
@pytest.mark.gl
def test_rendered_views_workers_are_reproducible_and_parent_has_no_context(tmp_path: Path) -> None:
    from torch_arelief.train.data import RenderedViews, StyleTarget

    ds = RenderedViews([None], 24, length=6, seed=5, target=StyleTarget(CelShading()), cache_dir=tmp_path)
    ds.prepare()  # curvature to the disk cache, no GL
    assert ds._raster is None
    assert any((tmp_path / "curvature").iterdir())
    # spawn: conftest's EGL probe made a context in this process, and a fork after that can hang.
    loader = torch.utils.data.DataLoader(
        ds, batch_size=3, num_workers=1, shuffle=False, multiprocessing_context="spawn"
    )
    batches = list(loader)
    assert ds._raster is None and ds.renders == 0  # only the worker rendered
    assert batches[0]["normal"].shape == (3, 3, 24, 24) and batches[0]["target"].shape == (3, 1, 24, 24)
    again = ds[4]  # the same item rendered in this process, as another worker would
    torch.testing.assert_close(again["normal"], batches[1]["normal"][1], atol=0, rtol=0)
    torch.testing.assert_close(again["target"], batches[1]["target"][1], atol=0, rtol=0)
    # Later epochs give other views; the same (seed, epoch, item) gives the same one.
    assert ds.view(4)["yaw"] != ds.view(4 + 6)["yaw"]
    assert ds.view(10)["yaw"] == RenderedViews([None], 24, length=6, seed=5).view(10)["yaw"]
    import pickle

    pickle.dumps(ds)  # the parent's dataset (and a rendered mesh) still pickles


@pytest.mark.gl
def test_rendered_views_are_the_pipelines_gbuffers() -> None:
    """The training views are the G-buffers the inference path draws for the same camera
    (pipeline.rasterize: a low-poly mesh refined for display), so a network trained on them sees
    what arelief render gives it."""
    import trimesh

    from torch_arelief import pipeline
    from torch_arelief.geometry.mesh import Mesh
    from torch_arelief.render.camera import Camera
    from torch_arelief.train.data import RenderedViews

    ico = trimesh.creation.icosphere(subdivisions=1)
    mesh = Mesh(ico.vertices, ico.faces, name="ico")
    ds = RenderedViews([mesh], 64, length=2, seed=1, samples=1)
    for i in range(2):
        g, p = ds.render(i)
        cam = Camera.fit(mesh, yaw=p["yaw"], pitch=p["pitch"], margin=p["margin"], aspect=1.0)
        ref = pipeline.rasterize(mesh, 64, cam, samples=1)
        torch.testing.assert_close(g.mask, ref.mask, atol=0, rtol=0)
        torch.testing.assert_close(g.normal, ref.normal, atol=1e-6, rtol=0)
        torch.testing.assert_close(g.convexity, ref.convexity, atol=1e-6, rtol=0)
        flat = pipeline.rasterize(mesh, 64, cam, samples=1, refine=False)
        assert float((g.mask - flat.mask).abs().sum()) > 10  # it is the refined surface, not the 80 faces


def test_step_batch_sampler_shards_and_resumes() -> None:
    from torch_arelief.train.data import StepBatchSampler

    full = list(StepBatchSampler(10, 4, 6, seed=1))
    shards = [list(StepBatchSampler(10, 4, 6, seed=1, rank=r, world_size=2)) for r in (0, 1)]
    assert [a + b for a, b in zip(*shards)] == full
    assert list(StepBatchSampler(10, 4, 6, seed=1, start_step=4)) == full[4:]
    with pytest.raises(ParameterError, match="divisible by the world size 3"):
        StepBatchSampler(10, 4, 6, world_size=3)


# -------------------------------------------------- 4./5. DDP, checkpoints
@pytest.mark.numerics
def test_two_process_gloo_equals_one_process(tmp_path: Path) -> None:
    """Same global batch (8) on 1 and on 2 processes: the same loss curve within 1e-5 (relative).

    Derivation, float32 (u = 2**-24): the two runs differ only in summation order (two partial
    gradients of 4 samples all-reduced against one of 8, and whatever order each CPU kernel's SIMD
    width takes). A reordered sum differs by a few u relative to its terms, so each step's update by
    ~4 u, and 5 steps compound to <= 5 * 4 u = 20 u of the loss while training descends (each step
    contracts a perturbation of the weights: lr |H| < 1). rtol = 1e-5 = 168 u leaves 8x over that
    (measured: 0.5 u under ATEN_CPU_CAPABILITY=default, 1 u under avx2).
    """
    import torch.multiprocessing as mp

    steps, batch = 5, 8
    one = tmp_path / "one"
    two = tmp_path / "two"
    two.mkdir()
    threads = torch.get_num_threads()
    try:
        ref = W.run(str(one), steps, batch, resume=False, every=steps)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(False)
    mp.spawn(W.ddp_main, args=(2, str(tmp_path / "init"), str(two), steps, batch), nprocs=2, join=True)
    got = json.loads((two / "losses.json").read_text())
    assert len(got) == steps
    torch.testing.assert_close(torch.tensor(got), torch.tensor(ref), rtol=1e-5, atol=1e-7)
    assert ref[-1] < ref[0]


def test_sigkill_and_resume_gives_the_same_weights(tmp_path: Path) -> None:
    steps, batch = 12, 4
    threads = torch.get_num_threads()
    try:
        W.run(str(tmp_path / "ref"), steps, batch, resume=False, every=100)
        ref = torch.load(tmp_path / "ref" / "final-0.pt")
        out = tmp_path / "killed"
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.Popen(
            [
                sys.executable,
                str(Path(__file__).parent / "_train_worker.py"),
                str(out),
                str(steps),
                str(batch),
                "0",
                "0.15",
            ],
            env=env,
        )
        ckpt = out / "checkpoint.pt"
        deadline = time.time() + 120
        step = 0
        while time.time() < deadline and proc.poll() is None:
            if ckpt.is_file():
                try:
                    step = int(torch.load(ckpt, weights_only=False)["step"])
                except Exception:  # noqa: BLE001 - never a half file (atomic), but be safe while polling
                    step = 0
                if step >= 3:
                    break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert 3 <= step < steps
        W.run(str(out), steps, batch, resume=True, every=100)
        resumed_from = [p.name for p in out.glob("final-*.pt")]
        assert resumed_from and resumed_from[0] != "final-0.pt"
        got = torch.load(out / resumed_from[0])
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(False)
    for k in ref:
        assert torch.equal(ref[k], got[k]), k
    rows = (out / "log.csv").read_text().strip().splitlines()
    assert len(rows) == steps + 1  # header + one row per step, none twice


def test_checkpoint_of_another_config_or_version_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from torch_arelief.train import checkpoint as C

    path = tmp_path / "c.pt"
    C.save_checkpoint(path, {"step": 1}, {"lr": 0.1, "model": "a"})
    assert C.load_checkpoint(path, {"lr": 0.1, "model": "a"})["step"] == 1
    with pytest.raises(CheckpointError, match="another config.*model"):
        C.load_checkpoint(path, {"lr": 0.1, "model": "b"})
    monkeypatch.setattr(C, "_version", lambda: "9.9.9")
    with pytest.raises(CheckpointError, match="9.9.9"):
        C.load_checkpoint(path, {"lr": 0.1, "model": "a"})
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        C.load_checkpoint(tmp_path / "junk.pt")


def test_train_model_refuses_a_batch_the_world_does_not_divide(monkeypatch: pytest.MonkeyPatch) -> None:
    from torch_arelief.train import loop

    monkeypatch.setattr(loop, "world", lambda: (0, 3))
    with pytest.raises(ParameterError, match="divisible by the world size 3"):
        loop.train_model(W.tiny_model(), W.Synthetic(), W.loss_fn, steps=1, batch_size=4, progress=False)


# ---------------------------------------------------- metrics, mixed precision
def test_foreground_ssim() -> None:
    from torch_arelief.train.metrics import foreground_ssim

    g = _sphere(b=1, size=32)
    img = CelShading(ARM.preset("convexity", 16))(g).detach() * 0.8 + 0.1 * g.normal[:, :1]
    assert float(foreground_ssim(img, img, g.mask)) == pytest.approx(1.0, abs=1e-5)
    const = torch.where(g.mask > 0, torch.full_like(img, float(img[g.mask > 0].mean())), img)
    fg = float(foreground_ssim(const, img, g.mask))
    whole = float(foreground_ssim(const, img, torch.ones_like(g.mask)))
    assert fg < whole and fg < 0.5


@pytest.mark.numerics
def test_bfloat16_autocast_tolerance_unet() -> None:
    """bfloat16 autocast of the U-Net against its float64 forward, within bounds derived from the format.

    Derivation. bfloat16 keeps 8 significand bits: round to nearest has unit roundoff
    ``u = 2**-8``, so every rounding of a value ``v`` errs by ``|dv| <= u |v|``. Under CPU
    autocast (torch 2.13, listed by a dispatch trace) the forward of ``UNet(5, 1, width=8,
    depth=2)`` rounds to bfloat16 at ``N = 45`` places on the way to one output: the input
    (1); in each of the ten conv-GroupNorm-SiLU units the weights, the conv output, the
    GroupNorm output and the SiLU output (4 x 10); the head's weights and output (2); the
    two bilinear upsamplings' outputs (2). Max pooling and concatenation only select or
    copy. Every CPU kernel torch has (oneDNN, ATen's cpublas, the scalar and the
    AVX2/AVX-512 paths) accumulates a bfloat16 dot product in float32, so a conv of
    ``K <= 9 * 48`` terms adds ``sqrt(K) * 2**-24 < 1e-6``: negligible. GroupNorm
    re-normalises every unit, so a relative error at one rounding reaches the output as the
    same relative error (gain ~1); which output elements round up or down is uncorrelated,
    so the N contributions add in quadrature:

    - relative RMS error ``rms(low - ref) / rms(ref) <= sqrt(N) * u = 0.026`` (each rounding
      taken at its worst magnitude ``u``; at the uniform-rounding rms ``u / sqrt(3)`` the
      estimate would be 0.015, which is what every kernel measures: 0.0146 with
      ATEN_CPU_CAPABILITY=default, 0.0152 with avx2 and with ONEDNN_MAX_CPU_ISA=SSE41);
      one significand bit fewer at every rounding (``u = 2**-7``, emulated) measures 0.040,
      past the bound, and so do a float8 cast (0.032) or a dropped skip channel (0.32);
    - maximum error ``<= N * u * max|ref| = 0.18 max|ref|``: all N roundings of one output
      aligned, the worst case. The maximum is dominated by the few outputs whose
      intermediate values sit near a rounding boundary, and so by which kernel the CPU
      picks (0.027 with default, 0.043 with avx2, for max|ref| = 1.37): it guards gross
      errors, the RMS guards precision.
    """
    import copy

    from torch_arelief.train.models import UNet

    torch.manual_seed(0)
    net = UNet(5, 1, width=8, depth=2).eval()
    x = torch.randn(2, 5, 32, 32)
    with torch.no_grad():
        ref = copy.deepcopy(net).double()(x.double())  # the truth: float64 rounding is ~1e-16
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = net(x).double()
    u, n_round = 2.0**-8, 45
    err = low - ref
    rel_rms = float(err.pow(2).mean().sqrt() / ref.pow(2).mean().sqrt())
    assert rel_rms <= n_round**0.5 * u, rel_rms
    assert float(err.abs().max()) <= n_round * u * float(ref.abs().max()), float(err.abs().max())


# --------------------------------------------------------------- the CLI
@pytest.mark.gl
def test_cli_fit_arm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from torch_arelief.cli import main
    from torch_arelief.gbuffer import GBuffer
    from torch_arelief.imageio import save_image

    gb = tmp_path / "scene.npz"
    assert main(["gbuffer", "-o", str(gb), "--size", "40"]) == 0
    g = GBuffer.load(gb)
    with torch.no_grad():
        save_image(CelShading(ARM.preset("relief", 16))(g), tmp_path / "target.png")
    arm_png = tmp_path / "arm.png"
    assert (
        main(
            [
                "fit-arm",
                str(gb),
                "--target",
                str(tmp_path / "target.png"),
                "--steps",
                "60",
                "--arm-size",
                "16",
                "-o",
                str(arm_png),
                "--coverage",
                str(tmp_path / "cov.png"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "final PSNR" in out and arm_png.is_file() and (tmp_path / "cov.png").is_file()
    psnr = float(out.split("mean ")[1].split(" dB")[0])
    assert psnr > 35  # 8-bit target: quantisation alone caps it near 59 dB
    assert ARM.load(arm_png).size == (16, 16)
    # Bad input: one picture for two inputs, and a picture of another size: typed errors, exit code 2.
    assert main(["fit-arm", str(gb), str(gb), "--target", str(tmp_path / "target.png"), "-o", str(arm_png)]) == 2
    save_image(torch.rand(1, 1, 20, 20), tmp_path / "small.png")
    assert main(["fit-arm", str(gb), "--target", str(tmp_path / "small.png"), "-o", str(arm_png)]) == 2
    assert "match gbuffers" in capsys.readouterr().err


# ------------------------------------------------- what `arelief batch` writes
def _tiny_meshes(folder: Path) -> Path:
    import trimesh

    folder.mkdir(parents=True, exist_ok=True)
    trimesh.creation.icosphere(subdivisions=2).export(folder / "sphere.obj")
    trimesh.creation.torus(1.0, 0.35, major_sections=24, minor_sections=12).export(folder / "torus.obj")
    return folder


@pytest.fixture(scope="module")
def small_batch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``arelief batch --gbuffers`` of two synthetic meshes, 3 views each, 32^2, cel (L0 fitted per view)."""
    from torch_arelief.batch import BatchConfig, run_batch

    root = tmp_path_factory.mktemp("train-batch")
    meshes = _tiny_meshes(root / "in")
    cfg = BatchConfig(
        styles=("cel", "descriptor"), size=(32, 32), views=3, seed=2, gbuffers=True, cache_dir=str(root / "cache")
    )
    summary = run_batch([meshes], root / "out", cfg, workers=1, progress="none")
    assert not summary.failed
    return root / "out"


@pytest.mark.gl
def test_batch_views_reads_a_batch_and_trains(small_batch: Path, tmp_path: Path) -> None:
    from torch_arelief.pipeline import build_shader
    from torch_arelief.train import BatchViews, StyleTarget, UNet, mesh_free_inputs, train_model

    ds = BatchViews(small_batch, "cel", channels=1)
    assert len(ds) == 6 and len(ds.sources) == 2
    it = ds[4]
    assert it["normal"].shape == (3, 32, 32) and it["convexity"].shape == (2, 32, 32)
    assert it["depth"].shape == it["mask"].shape == it["target"].shape == (1, 32, 32)
    assert it["light"].shape == (3,) and it["mesh"] in (0, 1)
    # The picture is the batch's cel shading of the stored G-buffer at the batch's L0 (up to 8-bit PNG).
    g = GBuffer.from_tensors(it["normal"], convexity=it["convexity"], mask=it["mask"], depth=it["depth"])
    again = build_shader("cel", scale=ds.scales[4], background=1.0)(g)[0]
    assert float((again - it["target"]).abs().max()) <= 1.0 / 255 + 1e-6
    # The same recomputed by a target function: StyleTarget(fit_scale=True) fits L0 as the batch did.
    fitted = BatchViews(small_batch, "cel", target=StyleTarget(build_shader("cel", background=1.0), fit_scale=True))
    assert float((fitted[4]["target"] - it["target"]).abs().max()) <= 1.0 / 255 + 1e-6
    assert BatchViews(small_batch, "descriptor")[0]["target"].shape == (3, 32, 32)
    with pytest.raises(ShapeError, match="not grey"):
        BatchViews(small_batch, "descriptor", channels=1)[0]

    def loss_fn(model: nn.Module, batch: dict) -> torch.Tensor:
        pred = model(mesh_free_inputs(batch["normal"], batch["depth"], batch["mask"]))
        d = (pred - batch["target"]) * batch["mask"]
        return ((d * d).sum(dim=(1, 2, 3)) / batch["mask"].sum(dim=(1, 2, 3)).clamp_min(1)).mean()

    torch.manual_seed(0)
    model = UNet(5, 1, width=4, depth=2)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    res = train_model(model, ds, loss_fn, steps=4, batch_size=4, lr=1e-2, out=tmp_path / "run", progress=False)
    assert res.step == 4 and len(res.history) == 4 and all(torch.isfinite(torch.tensor(h["loss"])) for h in res.history)
    assert (tmp_path / "run" / "checkpoint.pt").is_file()
    assert any(not torch.equal(before[k], v) for k, v in res.model.state_dict().items())
    assert res.history[-1]["loss"] < res.history[0]["loss"]


@pytest.mark.gl
def test_batch_views_bad_input(small_batch: Path, tmp_path: Path) -> None:
    from torch_arelief.batch import BatchConfig, run_batch
    from torch_arelief.train import BatchViews

    with pytest.raises(ParameterError, match="no manifest"):
        BatchViews(tmp_path)
    with pytest.raises(ParameterError, match="no \\['xtoon'\\] images"):
        BatchViews(small_batch, "xtoon")
    with pytest.raises(ParameterError, match="channels"):
        BatchViews(small_batch, "cel", channels=2)
    bare = tmp_path / "bare"
    cfg = BatchConfig(styles=("cel",), size=(16, 16), views=1, seed=0, gbuffers=False, cache_dir=str(tmp_path / "c"))
    run_batch([_tiny_meshes(tmp_path / "in")], bare, cfg, workers=1, progress="none")
    with pytest.raises(ParameterError, match="no G-buffers"):
        BatchViews(bare, "cel")


# ------------------------------------------------------------- the example
@pytest.mark.gl
def test_example_trains_a_tiny_run_from_renders_and_from_a_batch(
    small_batch: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A tiny run of examples/train_stylization.py both ways; its outputs exist and its table prints."""
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import train_stylization as EX
    finally:
        sys.path.pop(0)
    meshes = small_batch.parent / "in"
    deterministic, threads = torch.are_deterministic_algorithms_enabled(), torch.get_num_threads()
    try:
        _example_runs(EX, small_batch, meshes, tmp_path, capsys)
    finally:  # the example sets these process-wide; give the rest of the suite its settings back
        torch.use_deterministic_algorithms(deterministic)
        torch.set_num_threads(threads)


def _example_runs(EX: Any, small_batch: Path, meshes: Path, tmp_path: Path, capsys: Any) -> None:
    common = [
        "--size",
        "32",
        "--batch",
        "2",
        "--width",
        "4",
        "--eval-views",
        "2",
        "--workers",
        "0",
        "--threads",
        "1",
        "--meshes",
        str(meshes),
        "--held-out",
        "torus",
    ]
    assert EX.main(["--steps", "3", "--train", "sphere,builtin", "--out", str(tmp_path / "render"), *common]) == 0
    out = capsys.readouterr().out
    assert "network" in out and "analytic mesh-free" in out
    for name in ("checkpoint.pt", "log.csv", "loss.png", "before_after.png", "results.json"):
        assert (tmp_path / "render" / name).is_file(), name
    res = json.loads((tmp_path / "render" / "results.json").read_text())
    assert res["steps"] == 3 and set(res["held-out meshes"]["network"]) == {"psnr", "ssim"}
    assert EX.main(["--steps", "2", "--data", str(small_batch), "--out", str(tmp_path / "batch"), *common]) == 0
    res = json.loads((tmp_path / "batch" / "results.json").read_text())
    assert res["steps"] == 2 and res["data"] == str(small_batch.resolve())
    with pytest.raises(ParameterError, match="--size"):
        EX.main(
            ["--steps", "1", "--data", str(small_batch), "--out", str(tmp_path / "bad"), *common[2:], "--size", "64"]
        )


def test_style_target_fit_scale_matches_auto_scale() -> None:
    """``fit_scale=True`` is the style at ``auto_scale`` of the view, for cel and for the others' own ``.scale``."""
    from torch_arelief.relief import auto_scale
    from torch_arelief.styles.lambert import LambertShading
    from torch_arelief.train import StyleTarget

    g = _sphere(1, 24)
    light = torch.tensor([0.3, 0.5, 0.8])
    l0 = auto_scale(g.normal, g.mask, 2.0)
    assert abs(l0 - 0.05) > 0.05  # far from the fixed default, so the pictures differ
    for style, fixed in (
        (CelShading(), CelShading(scale=l0)),
        (CounterShading(temperature=0.1), CounterShading(temperature=0.1, scale=l0)),
    ):
        got = StyleTarget(style, fit_scale=True)(g, light)
        torch.testing.assert_close(got, StyleTarget(fixed)(g, light))
        assert (style.relief if hasattr(style, "relief") else style).scale == 0.05  # put back after the call
    with pytest.raises(ParameterError, match="no curvedness scale"):
        StyleTarget(LambertShading(), fit_scale=True)
