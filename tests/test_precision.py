"""The precision policy at the public edge (issue 24, item 4; ``checks.full_precision``).

With bfloat16 / float16 inputs, or under autocast, every style computes in float32 where
precision matters (curvedness, thresholds, ``grid_sample``), accepts mixed dtypes and
channels-last tensors, keeps gradients, and returns the promoted dtype of its per-pixel
inputs. The pictures are held to 2/255 of the float32 computation on 99 % of the foreground.

Why 2/255 holds by construction, not by luck: the computation itself runs in float32, so
the only low-precision roundings left are (a) the inputs' (the reference is computed from the
*same* rounded inputs cast up, so they cancel) and (b) the final cast of the output to the
input dtype: bfloat16 keeps 8 significant bits, so a value in [0, 1] moves by at most
2^-9 = 0.00195 (float16: 2^-12), below 2/255 = 0.0078. Under autocast with float32 inputs
the policy disables autocast inside, so the result is the float32 one exactly.
Without the policy, torch 2.13's CPU ``grid_sample`` in half precision is wrong on 34-45 % of
samples, which moves 39 % of cel pixels by more than 0.1: these tests fail then.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _analytic_surfaces import raycast  # noqa: E402

from torch_arelief import ARM, GBuffer, curvedness  # noqa: E402
from torch_arelief.checks import result_dtype  # noqa: E402
from torch_arelief.pipeline import build_shader  # noqa: E402
from torch_arelief.styles import STYLES  # noqa: E402

pytestmark = pytest.mark.numerics

LOW = (torch.bfloat16, torch.float16)
TOL = 2.0 / 255.0


def _style(name: str) -> nn.Module:
    # exaggerated shading smooths the normal image itself (no rasterised smoothed normals here)
    kw = {"source": "image", "num_scales": 2} if name == "exaggerated" else {}
    return build_shader(name, **kw).eval()


@pytest.fixture(scope="module")
def egg() -> GBuffer:
    """An egg-crate height field, ray-cast: analytic normals, depth, and D from the true curvatures."""
    n, d, m, k = raycast("eggcrate", 64, 40.0)
    norm = np.sqrt((k * k).sum(axis=0, keepdims=True))
    dd = np.where(norm > 1e-9, k / np.maximum(norm, 1e-300), 0.0)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))[None].float()  # noqa: E731
    return GBuffer.from_tensors(t(n), t(dd), t(m), depth=t(d))


def _agree(low: torch.Tensor, ref: torch.Tensor, mask: torch.Tensor) -> float:
    """The share of foreground pixels whose every channel is within 2/255."""
    err = (low.float() - ref.float()).abs().amax(dim=1, keepdim=True)
    fg = mask > 0.5
    return float((err[fg] <= TOL).float().mean())


@pytest.mark.parametrize("name", list(STYLES))
@pytest.mark.parametrize("dtype", LOW, ids=["bf16", "fp16"])
def test_autocast_matches_float32(name: str, dtype: torch.dtype, egg: GBuffer) -> None:
    module = _style(name)
    with torch.no_grad():
        ref = module(egg)
        with torch.autocast("cpu", dtype=dtype):
            out = module(egg)
    assert out.dtype == torch.float32  # float32 inputs: float32 out, autocast or not
    assert _agree(out, ref, egg.mask) >= 0.99


@pytest.mark.parametrize("name", list(STYLES))
@pytest.mark.parametrize("dtype", LOW, ids=["bf16", "fp16"])
def test_low_precision_buffers(name: str, dtype: torch.dtype, egg: GBuffer) -> None:
    module = _style(name)
    low = egg.to(dtype)
    with torch.no_grad():
        out = module(low)
        ref = module(low.to(torch.float32))  # the same rounded inputs, computed in float32
    assert out.dtype == dtype  # the promoted dtype of the inputs
    assert torch.isfinite(out.float()).all()
    assert _agree(out, ref, egg.mask) >= 0.99


@pytest.mark.parametrize("name", [n for n, s in STYLES.items() if "convexity" in s.reads])
def test_mixed_dtypes_and_channels_last(name: str, egg: GBuffer) -> None:
    """A bf16 normal beside a float32 convexity (the issue's DTypeError), and channels-last tensors."""
    module = _style(name)
    names = module.gbuffer_inputs
    fields = {"normal": egg.normal.bfloat16(), "convexity": egg.convexity, "mask": egg.mask}
    with torch.no_grad():
        out = module(*[fields[k] for k in names])
        ref = module(*[fields[k].float() for k in names])
        cl = module(*[fields[k].float().contiguous(memory_format=torch.channels_last) for k in names])
    assert out.dtype == torch.float32  # bf16 beside float32 promotes to float32
    assert _agree(out, ref, egg.mask) >= 0.99
    torch.testing.assert_close(cl, ref, rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", list(STYLES))
def test_gradients_reach_low_precision_inputs(name: str, egg: GBuffer) -> None:
    module = _style(name)
    if name == "counter":
        module.temperature = 0.05  # the hard threshold has no gradient by design
    normal = egg.normal.bfloat16().requires_grad_(True)
    fields = {"normal": normal, "convexity": egg.convexity.bfloat16(), "mask": egg.mask.bfloat16()}
    out = module(*[fields[k] for k in module.gbuffer_inputs])
    out.float().sum().backward()
    assert normal.grad is not None and normal.grad.dtype == torch.bfloat16
    assert torch.isfinite(normal.grad.float()).all() and float(normal.grad.float().abs().sum()) > 0


def test_functions_follow_the_policy(egg: GBuffer) -> None:
    n16, m16 = egg.normal.half(), egg.mask.half()
    out = curvedness(n16, m16)
    assert out.dtype == torch.float16
    # computed in float32 from the same inputs: only the output's float16 rounding (2^-11 relative) is left
    torch.testing.assert_close(out.float(), curvedness(n16.float(), m16.float()), rtol=2.0**-10, atol=1e-6)
    assert curvedness(n16, egg.mask).dtype == torch.float32  # float16 beside float32 promotes
    assert result_dtype(torch.zeros(1, dtype=torch.bfloat16), torch.zeros(1)) == torch.float32
    assert result_dtype(torch.zeros(1, dtype=torch.bfloat16)) == torch.bfloat16


class _Net(nn.Module):
    """A conv in front of a style with a learnable ARM: a stylisation network's last layers."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, 3, 3, padding=1)
        with torch.no_grad():  # start at the identity, so the normals are the G-buffer's
            self.conv.weight.zero_()
            self.conv.weight[:, :, 1, 1] = torch.eye(3)
            self.conv.bias.zero_()
        self.style = build_shader("cel", arm=ARM(torch.full((1, 16, 16), 0.5), learnable=True))

    def forward(self, g: GBuffer) -> torch.Tensor:
        n = self.conv(g.normal) * g.mask  # bf16 under autocast
        return self.style(n, g.convexity, g.mask)


def test_learnable_arm_behind_a_bf16_network_trains(egg: GBuffer) -> None:
    torch.manual_seed(0)
    target = build_shader("cel", arm="convexity")(egg).detach()
    net = _Net()
    opt = torch.optim.Adam(net.style.arm.parameters(), lr=0.05)

    def loss() -> torch.Tensor:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = net(egg)
        return ((out.float() - target) ** 2 * egg.mask).sum() / egg.mask.sum()

    first = float(loss())
    for _ in range(30):
        opt.zero_grad()
        value = loss()
        value.backward()
        assert net.style.arm.texture.grad is not None and float(net.style.arm.texture.grad.abs().sum()) > 0
        opt.step()
    assert float(loss()) < 0.5 * first
