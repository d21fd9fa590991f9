"""Property-based fuzzing of the public API and the CLI (Hypothesis).

The contract every property asserts, for any input at all:

- the call raises an error of ``torch_arelief.errors`` (an :class:`AReliefError`), or
- it returns a finite result in the documented range (images in ``[0, 1]``,
  curvedness ``>= 0``, ARM lookups within the texture's range, ...);
- the CLI exits 0 having written its output, or exits 2 with a one-line message
  and no traceback.

Inputs cover shapes (wrong ranks, channel counts, empty and 1x1 sizes), dtypes
(half precision, integers, bool), devices (``meta``), values (NaN, +-inf, 1e30,
out of range) and hostile scalars (NaN, huge, negative, strings, bools, None).

Profiles (README "Reliability"): ``ci`` (default: 200 examples per property,
derandomized so a run is reproducible, the whole file well under 2 minutes) and
``long`` (10,000 examples, random seeds: a failure prints the ``@seed`` and the
blob to reproduce it). Select with ``ARELIEF_FUZZ_PROFILE=long``; override the
count with ``ARELIEF_FUZZ_EXAMPLES=N``.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import torch_arelief as ar
from torch_arelief.errors import AReliefError

_COMMON = dict(
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
settings.register_profile("ci", max_examples=200, derandomize=True, **_COMMON)
settings.register_profile("long", max_examples=10_000, derandomize=False, **_COMMON)
_PROFILE = os.environ.get("ARELIEF_FUZZ_PROFILE", "ci")
_EXAMPLES = int(os.environ.get("ARELIEF_FUZZ_EXAMPLES", "0")) or settings.get_profile(_PROFILE).max_examples
fuzz = settings(settings.get_profile(_PROFILE), max_examples=_EXAMPLES)
# CLI examples run whole commands (files, PNG encoding): a quarter as many.
fuzz_cli = settings(fuzz, max_examples=max(10, _EXAMPLES // 4))


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    """One intra-op thread while fuzzing: the tensors are tiny, and on a shared 2-core
    machine thread hand-offs cost 100x the work (restored afterwards)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        import numba

        nb_threads = numba.get_num_threads()
        numba.set_num_threads(1)
    except ImportError:  # pragma: no cover
        numba, nb_threads = None, 0
    yield
    torch.set_num_threads(threads)
    if numba is not None:
        numba.set_num_threads(nb_threads)


#: Tolerance on documented ranges (float rounding, half precision). Derivation: the layers compute in
#: float32 (precision is decided at the edge) and clamp or normalise to their range, so the float32
#: rounding past a bound is a few u = 2**-24 per operation (< 1e-5 for any depth here); rounding the
#: result to float16 / bfloat16 cannot cross 0 or 1, both exact in every format (rounding is monotone).
#: 1e-3 is 100x that. A low-precision step inside a layer that overshoots 1 fails in bfloat16 (its next
#: value above 1 is 1 + 2**-7); float16's, 1 + 2**-10, sits just inside, two ulps do not.
_TOL = 1e-3

SPECIALS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 0.0, 1.0, -1.0, 2.0, 1e-30)
DTYPES = (torch.float32,) * 6 + (torch.float64, torch.float16, torch.bfloat16, torch.int64, torch.bool)


# ------------------------------------------------------------------ strategies
@st.composite
def tensors(
    draw: st.DrawFn,
    channels: int | None = None,
    *,
    rank: int = 4,
    batch: int | None = None,
    size: tuple[int, int] | None = None,
    kind: str = "any",
) -> torch.Tensor:
    """A hostile tensor: mostly of the asked shape and a float dtype, sometimes not.

    ``kind``: ``"unit"`` (unit vectors along dim 1, as normals), ``"mask"`` (0/1 and
    fractions), ``"any"`` (uniform in [-2, 2]). A few entries are replaced by
    specials (NaN, inf, 1e30, ...).
    """
    wrong_shape = draw(st.integers(0, 19)) == 0
    if wrong_shape:
        shape = tuple(draw(st.lists(st.integers(0, 5), min_size=0, max_size=5)))
    else:
        b = batch if batch is not None else draw(st.integers(0, 2))
        c = channels if channels is not None else draw(st.integers(1, 4))
        h, w = size if size is not None else (draw(st.integers(0, 9)), draw(st.integers(0, 9)))
        shape = (b, c, h, w) if rank == 4 else (c, h, w)
    dtype = draw(st.sampled_from(DTYPES)) if draw(st.integers(0, 9)) == 0 else torch.float32
    seed = draw(st.integers(0, 2**31 - 1))
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(shape, generator=g, dtype=torch.float64) * 4 - 2
    if kind == "unit" and len(shape) >= 2 and shape[1] > 0:
        x = torch.nn.functional.normalize(x, dim=1)
    elif kind == "mask":
        x = (x > -1).double() * torch.where(
            torch.rand(shape, generator=g, dtype=torch.float64) < 0.2,
            torch.rand(shape, generator=g, dtype=torch.float64),
            torch.ones(shape),
        )
    if x.numel() and draw(st.booleans()):
        flat = x.flatten()
        for _ in range(draw(st.integers(1, 3))):
            flat[draw(st.integers(0, x.numel() - 1))] = draw(st.sampled_from(SPECIALS))
        x = flat.view(shape)
    if draw(st.integers(0, 14)) == 0:
        x = x * draw(st.sampled_from((100.0, -1.0, 1e-3, 5.0)))
    x = x.to(dtype) if dtype != torch.bool else x > 0
    if draw(st.integers(0, 24)) == 0:
        x = x.to("meta")
    elif draw(st.integers(0, 19)) == 0 and x.dim() == 4:
        x = x.contiguous(memory_format=torch.channels_last)
    return x


def numbers(lo: float = 0.0, hi: float = 10.0) -> st.SearchStrategy[Any]:
    """A scalar parameter: mostly plausible, sometimes hostile."""
    return st.one_of(
        st.floats(lo, hi),
        st.floats(lo, hi),
        st.floats(lo, hi),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-(10**20), 10**20),
        st.sampled_from(
            [0, -1, 1e6, 1e30, True, None, "1", math.nan, [1.0], torch.tensor(0.5), torch.tensor([0.5, 0.5])]
        ),
    )


def colours() -> st.SearchStrategy[Any]:
    grey = st.one_of(st.floats(0, 1), st.floats(-2, 3), st.sampled_from([math.nan, math.inf, 255, "white", True]))
    return st.one_of(
        grey, st.lists(grey, min_size=0, max_size=5).map(tuple), st.none(), st.just(torch.tensor([0.2, 0.4, 0.6]))
    )


def lights() -> st.SearchStrategy[Any]:
    f = st.one_of(st.floats(-2, 2), st.sampled_from([math.nan, math.inf, 0.0]))
    return st.one_of(
        st.tuples(f, f, f),
        st.lists(f, max_size=4).map(tuple),
        st.just(torch.zeros(3)),
        st.just(torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])),
        st.just("up"),
        st.builds(lambda a, e: ar.Light.from_angles(a, e), st.floats(-180, 180), st.floats(-89, 89)),
    )


@st.composite
def gbuffer_inputs(draw: st.DrawFn) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Normal, convexity and mask of one size (each may still be hostile on its own)."""
    b, h, w = draw(st.integers(0, 2)), draw(st.integers(0, 9)), draw(st.integers(0, 9))
    n = draw(tensors(3, batch=b, size=(h, w), kind="unit"))
    d = draw(tensors(2, batch=b, size=(h, w), kind="unit"))
    m = draw(tensors(1, batch=b, size=(h, w), kind="mask"))
    return n, d, m


# --------------------------------------------------------------------- contract
def in_range(out: Any, lo: float | None = 0.0, hi: float | None = 1.0) -> None:
    assert isinstance(out, torch.Tensor), type(out)
    assert out.device.type != "meta", "a computing function returned a meta tensor instead of a DeviceError"
    if out.numel() == 0:
        return
    v = out.detach().double()
    assert torch.isfinite(v).all(), f"non-finite output: {v.flatten()[:8].tolist()}"
    if lo is not None:
        assert float(v.min()) >= lo - _TOL, f"output below {lo}: {float(v.min())}"
    if hi is not None:
        assert float(v.max()) <= hi + _TOL, f"output above {hi}: {float(v.max())}"


def contract(call: Callable[[], Any], check: Callable[[Any], None] = in_range) -> None:
    """A library error, or a result that passes ``check``. Anything else fails the property."""
    try:
        out = call()
    except AReliefError as exc:
        assert str(exc).strip(), "an error without a message"
        return
    check(out)


# ------------------------------------------------------------- tensor functions
@fuzz
@given(gbuffer_inputs(), numbers(0.1, 6.0), st.sampled_from(["auto", "reference", "fast", "nope"]))
def test_fuzz_curvedness(inputs: Any, sigma: Any, backend: str) -> None:
    n, _, m = inputs
    contract(lambda: ar.curvedness(n, m, sigma, backend=backend), lambda o: in_range(o, 0.0, None))


@fuzz
@given(gbuffer_inputs(), numbers(0.1, 6.0), numbers(0.001, 1.0))
def test_fuzz_apparent_relief(inputs: Any, sigma: Any, scale: Any) -> None:
    n, d, m = inputs
    bound = (
        float(d.detach().double().nan_to_num(0, 0, 0).abs().max())
        if d.numel() and d.device.type != "meta" and d.is_floating_point()
        else 1.0
    )
    contract(lambda: ar.apparent_relief(n, d, m, sigma, scale), lambda o: in_range(o, -bound, bound))


@fuzz
@given(
    tensors(2, kind="any"),
    st.one_of(tensors(rank=3, size=(4, 5), kind="mask"), tensors(rank=3, kind="any")),
    st.sampled_from(["bilinear", "nearest", "bicubic", "cubic"]),
)
def test_fuzz_arm_lookup(s: torch.Tensor, texture: torch.Tensor, mode: str) -> None:
    def check(out: torch.Tensor) -> None:
        if out.numel() == 0:
            return in_range(out)
        t = texture.detach().double()
        # bicubic overshoots between texels by design; bilinear / nearest stay inside the texture's range.
        slack = 0.5 if mode == "bicubic" else 0.0
        in_range(out, float(t.min()) - slack, float(t.max()) + slack)

    contract(lambda: ar.arm_lookup(s, texture, mode=mode), check)


@fuzz
@given(tensors(kind="any"), tensors(1, kind="mask"), colours())
def test_fuzz_cel_shading(relief: torch.Tensor, mask: torch.Tensor, background: Any) -> None:
    contract(lambda: ar.cel_shading(relief, mask, background))


@fuzz
@given(tensors(kind="any"), tensors(1, kind="mask"), colours())
def test_fuzz_composite(image: torch.Tensor, mask: torch.Tensor, background: Any) -> None:
    def check(out: torch.Tensor) -> None:
        if image.numel() == 0 or image.device.type == "meta":
            return in_range(out, None, None)
        v = image.detach().double()
        v = v[torch.isfinite(v)]
        lo = min(float(v.min()) if v.numel() else 0.0, 0.0)
        hi = max(float(v.max()) if v.numel() else 1.0, 1.0)
        in_range(out, lo, hi)

    contract(lambda: ar.composite(image, mask, background), check)


@fuzz
@given(gbuffer_inputs(), lights(), numbers(0.0, 1.0), colours(), colours())
def test_fuzz_lambert(inputs: Any, light: Any, ambient: Any, albedo: Any, background: Any) -> None:
    n, _, m = inputs
    contract(lambda: ar.lambert_shading(n, m, light, ambient, albedo, background))


@fuzz
@given(
    gbuffer_inputs(),
    st.one_of(st.none(), tensors(1, kind="any")),
    lights(),
    st.one_of(st.sampled_from(["detail", "two-tone", "smooth", "warm-cool", "nope"]), tensors(rank=3, kind="mask")),
    colours(),
    st.sampled_from(["unit", "signed", "other"]),
)
def test_fuzz_xtoon(inputs: Any, relief: Any, light: Any, toon: Any, background: Any, tone: str) -> None:
    n, _, m = inputs
    contract(lambda: ar.xtoon_shading(n, m, relief, light, toon, background, tone=tone))


@fuzz
@given(
    gbuffer_inputs(),
    tensors(1, kind="any"),
    lights(),
    st.one_of(st.none(), numbers(0.001, 1.0)),
    st.one_of(st.none(), st.tuples(colours(), colours()), colours()),
    colours(),
)
def test_fuzz_counter(inputs: Any, relief: Any, light: Any, temperature: Any, colors: Any, background: Any) -> None:
    n, _, m = inputs
    contract(
        lambda: ar.counter_shading(n, m, relief, light, temperature=temperature, colors=colors, background=background)
    )


@fuzz
@given(
    gbuffer_inputs(),
    st.integers(0, 3),
    st.one_of(st.none(), tensors(1, kind="any")),
    lights(),
    numbers(0.1, 50.0),
    numbers(-3.0, 3.0),
    numbers(0.0, 1.0),
    colours(),
)
def test_fuzz_exaggerated(
    inputs: Any, b: int, relief: Any, light: Any, contrast: Any, lam: Any, ambient: Any, background: Any
) -> None:
    n, _, m = inputs
    sn = n.repeat(1, b + 1, 1, 1) if n.dim() == 4 else n
    contract(
        lambda: ar.exaggerated_shading(
            sn, m, relief, light, contrast=contrast, lam=lam, ambient=ambient, background=background
        )
    )


@fuzz
@given(gbuffer_inputs(), st.integers(-1, 10), numbers(0.1, 3.0))
def test_fuzz_image_space_smoothing(inputs: Any, b: int, sigma0: Any) -> None:
    from torch_arelief.geometry.smoothing import image_space_smoothed_normals

    n, _, m = inputs

    def check(out: torch.Tensor) -> None:
        in_range(out, -1.0, 1.0)
        if out.numel():
            lengths = out.detach().double().unflatten(1, (-1, 3)).norm(dim=2)
            assert bool((((lengths - 1).abs() < 1e-2) | (lengths < 1e-6)).all()), "neither unit nor zero"

    contract(lambda: image_space_smoothed_normals(n, m, b, sigma0), check)


# ----------------------------------------------------------------------- modules
# Small ARMs and toon textures: building the 256^2 defaults is not what is fuzzed here.
_ARMS = {name: ar.ARM.preset(name, size=16) for name in ("convexity", "relief", "colorcode")}
MODULES: dict[str, Callable[..., torch.nn.Module]] = {
    "CelShading": lambda p: ar.CelShading(
        _ARMS[p["arm"]], sigma=p["sigma"], scale=p["scale"], background=p["background"]
    ),
    "XToonShading": lambda p: ar.XToonShading(
        _ARMS["relief"],
        toon=p["toon"],
        sigma=p["sigma"],
        scale=p["scale"],
        light=p["light"],
        background=p["background"],
    ),
    "CounterShading": lambda p: ar.CounterShading(
        _ARMS["relief"], sigma=p["sigma"], temperature=p["temperature"], colors=p["colors"], background=p["background"]
    ),
    "ExaggeratedShading": lambda p: ar.ExaggeratedShading(
        _ARMS["relief"],
        num_scales=p["b"],
        contrast=p["contrast"],
        source="image",
        light=p["light"],
        background=p["background"],
    ),
    "LambertShading": lambda p: ar.LambertShading(
        light=p["light"], ambient=p["ambient"], albedo=p["albedo"], background=p["background"]
    ),
}
RANGES = {"ApparentRelief": (-1.0, 1.0), "Curvedness": (0.0, None)}


@fuzz
@given(
    st.sampled_from(sorted(MODULES) + ["ApparentRelief", "Curvedness"]),
    st.fixed_dictionaries(
        {
            "sigma": numbers(0.1, 6.0),
            "scale": numbers(0.001, 1.0),
            "background": colours(),
            "light": lights(),
            "temperature": st.one_of(st.none(), numbers(0.001, 1.0)),
            "colors": st.one_of(st.none(), st.tuples(colours(), colours())),
            "b": st.one_of(st.integers(0, 3), st.sampled_from([-1, 9, 100, 2.0])),
            "contrast": numbers(0.1, 50.0),
            "ambient": numbers(0.0, 1.0),
            "albedo": colours(),
            "arm": st.sampled_from(sorted(_ARMS)),
            "toon": st.one_of(st.sampled_from(["two-tone", "nope"]), tensors(rank=3, size=(4, 6), kind="mask")),
        }
    ),
    gbuffer_inputs(),
    st.integers(0, 4),
)
def test_fuzz_modules(name: str, params: dict[str, Any], inputs: Any, how: int) -> None:
    try:
        if name == "ApparentRelief":
            module = ar.ApparentRelief(params["sigma"], params["scale"])
        elif name == "Curvedness":
            module = ar.Curvedness(params["sigma"])
        else:
            module = MODULES[name](params)
    except AReliefError:
        return
    n, d, m = inputs
    fields = getattr(
        module, "gbuffer_inputs", ("normal", "mask") if name == "Curvedness" else ("normal", "convexity", "mask")
    )
    by_name = {"normal": n, "convexity": d, "mask": m}

    def call() -> Any:
        if how == 0:  # a GBuffer
            return module(ar.GBuffer.from_tensors(n, convexity=d, mask=m))
        if how == 1:  # too few arguments
            return module(*[by_name[f] for f in fields][:-1])
        if how == 2:  # nothing
            return module()
        return module(*[by_name[f] for f in fields])

    lo, hi = RANGES.get(name, (0.0, 1.0))
    contract(call, lambda o: in_range(o, lo, hi))


# --------------------------------------------------------------------------- ARM
@fuzz
@given(
    st.sampled_from(["colorcode", "features", "convexity", "relief", "nope"]),
    st.one_of(st.integers(-3, 40), st.sampled_from([10**9, 4097, 2.5, True, "64"])),
    st.lists(
        st.tuples(
            st.tuples(numbers(-1, 1), numbers(-1, 1)), numbers(0.01, 1.0), colours(), numbers(0, 1), numbers(0, 1)
        ),
        max_size=3,
    ),
)
def test_fuzz_arm_presets_and_painting(name: str, size: Any, strokes: list[Any]) -> None:
    try:
        arm = ar.ARM.preset(name, size=size)
    except AReliefError:
        return
    for center, radius, value, opacity, hardness in strokes:
        contract(lambda: arm.paint(center, radius, value, opacity, hardness), lambda o: None)
    in_range(arm.texture)


@fuzz
@given(tensors(rank=3, kind="mask"), st.booleans())
def test_fuzz_arm_construction(texture: torch.Tensor, learnable: bool) -> None:
    def check(arm: Any) -> None:
        if texture.device.type != "meta":
            in_range(arm.texture)

    contract(lambda: ar.ARM(texture, learnable=learnable), check)


# ------------------------------------------------------------------------ meshes
OBJ = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n"


@st.composite
def mesh_bytes(draw: st.DrawFn) -> bytes:
    """Valid OBJ text with mutations: bytes flipped, lines dropped or duplicated, numbers replaced."""
    how = draw(st.integers(0, 4))
    if how == 0:
        return draw(st.binary(max_size=400))
    lines = OBJ.split(b"\n")
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.integers(0, 4))
        if op == 0:
            lines.pop(i) if len(lines) > 1 else None
        elif op == 1:
            lines.insert(i, lines[i])
        elif op == 2:
            tok = draw(st.sampled_from([b"nan", b"inf", b"1e30", b"-1e400", b"99", b"-5", b"0", b"x", b"\xe9", b""]))
            parts = lines[i].split(b" ")
            if len(parts) > 1:
                parts[draw(st.integers(1, len(parts) - 1))] = tok
            lines[i] = b" ".join(parts)
        elif op == 3:
            lines.insert(i, b"# " + draw(st.binary(max_size=20)).replace(b"\n", b""))
        else:
            lines[i] = draw(st.binary(max_size=30)).replace(b"\n", b"")
    return b"\n".join(lines)


@fuzz
@given(mesh_bytes(), st.sampled_from(["obj", "off", "stl", "ply"]))
def test_fuzz_mesh_file_contents(data: bytes, ext: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / f"m.{ext}"
        p.write_bytes(data)

        def check(mesh: Any) -> None:
            assert np.isfinite(mesh.vertices).all() and mesh.num_faces > 0
            assert mesh.faces.min() >= 0 and mesh.faces.max() < mesh.num_vertices

        contract(lambda: ar.load_mesh(p), check)


@fuzz
@given(
    st.lists(st.lists(st.one_of(st.floats(-3, 3), st.sampled_from(SPECIALS)), min_size=3, max_size=3), max_size=6),
    st.lists(st.lists(st.integers(-2, 7), min_size=3, max_size=3), max_size=6),
)
def test_fuzz_mesh_arrays(vertices: list[Any], faces: list[Any]) -> None:
    def check(mesh: Any) -> None:
        assert np.isfinite(mesh.vertices).all() and mesh.num_faces > 0

    contract(
        lambda: ar.load_mesh(
            __import__("trimesh").Trimesh(
                np.array(vertices).reshape(-1, 3), np.array(faces, dtype=np.int64).reshape(-1, 3), process=False
            )
        ),
        check,
    )
    contract(lambda: ar.Mesh(vertices, faces), lambda mesh: None)


# ---------------------------------------------------------------------------- CLI
def _run_cli(argv: list[str]) -> tuple[int, str, str]:
    from torch_arelief.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as e:  # argparse
            code = e.code if isinstance(e.code, int) else 2
    return int(code), out.getvalue(), err.getvalue()


def _cli_contract(argv: list[str], output: Path | None) -> None:
    code, out, err = _run_cli(argv)
    assert "Traceback" not in err + out, err
    if code == 0:
        if output is not None and argv[0] in ("render", "arm", "gbuffer"):
            assert output.is_file(), f"exit 0 but {output} not written: {out!r}"
        return
    assert code == 2, (code, err)
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("arelief"), lines[0]


def _analytic_gbuffer(size: tuple[int, int]) -> ar.GBuffer:
    h, w = size
    y, x = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    r2 = x**2 + y**2
    m = (r2 < 0.8).float()
    n = torch.stack([x, -y, torch.sqrt((1 - r2).clamp_min(0.05))])
    n = n / n.norm(dim=0, keepdim=True) * m
    gb = ar.GBuffer.from_tensors(n, convexity=torch.stack([m, m]) * 0.7071, mask=m[None])
    return gb


@pytest.fixture
def fast_raster(monkeypatch: pytest.MonkeyPatch) -> None:
    """Replace the GL rasterizer by an analytic G-buffer (the CLI fuzz tests the command, not GL).

    Mesh files are still read with ``load_mesh`` (their contents are fuzzed too), and
    the rasterizer's bounds are still checked first.
    """
    from torch_arelief import pipeline

    def fake(
        mesh: Any = None,
        size: tuple[int, int] = (512, 512),
        *,
        samples: int = 1,
        num_scales: int | None = None,
        **kw: Any,
    ) -> ar.GBuffer:
        from torch_arelief.checks import MAX_NUM_SCALES, check_int, check_samples

        check_samples(samples)
        if num_scales is not None:
            check_int(num_scales, "num_scales", 0, MAX_NUM_SCALES)
        if mesh is not None:
            ar.load_mesh(mesh)
        gb = _analytic_gbuffer(size)
        if num_scales is not None:
            gb = ar.GBuffer.from_tensors(
                gb.normal,
                convexity=gb.convexity,
                mask=gb.mask,
                smoothed_normals=gb.normal.repeat(1, num_scales + 1, 1, 1),
            )
        return gb

    monkeypatch.setattr(pipeline, "rasterize", fake)


def _floats_text() -> st.SearchStrategy[str]:
    return st.one_of(
        st.floats(-5, 50).map(lambda v: f"{v:.3g}"),
        st.sampled_from(["nan", "inf", "-inf", "1e30", "0", "-1", "abc", "", "1e-30", "1,2"]),
    )


@st.composite
def render_argv(draw: st.DrawFn, tmp: Path) -> tuple[list[str], Path]:
    argv = ["render"]
    source = draw(st.integers(0, 4))
    if source == 1:
        argv += ["--gbuffer", str(tmp / "good.npz")]
    elif source == 2:
        argv += [
            "--gbuffer",
            str(tmp / draw(st.sampled_from(["bad.npz", "nan.npz", "int.npz", "shape.npz", "missing.npz", "loop.npz"]))),
        ]
    elif source == 3:
        argv += [str(tmp / draw(st.sampled_from(["good.obj", "bad.obj", "latin1.obj", "missing.obj", "x.xyz"])))]
    elif source == 4:  # fuzzed file contents: a mesh, a G-buffer or an ARM of random / mutated bytes
        kind = draw(st.sampled_from(["obj", "npz", "png"]))
        data = draw(mesh_bytes()) if kind == "obj" else draw(st.binary(max_size=300))
        if kind == "npz" and draw(st.booleans()):
            buf = io.BytesIO()
            np.savez(buf, normal=np.zeros((1, 3, 4, 4), np.float32), mask=np.ones((1, 1, 4, 4), np.float32))
            raw = bytearray(buf.getvalue())
            for _ in range(draw(st.integers(1, 8))):
                raw[draw(st.integers(0, len(raw) - 1))] = draw(st.integers(0, 255))
            data = bytes(raw)
        fz = tmp / f"fz.{kind}"
        fz.write_bytes(data)
        argv += {"obj": [str(fz)], "npz": ["--gbuffer", str(fz)], "png": ["--arm", str(fz)]}[kind]
    out = tmp / draw(st.sampled_from(["o.png", "o.PNG", "o", "o.jpg", "sub/o.png", "."]))
    argv += ["-o", str(out) + ("/" if draw(st.integers(0, 30)) == 0 else "")]
    flags = {
        "--style": st.sampled_from(
            ["cel", "descriptor", "lambert", "xtoon", "counter", "exaggerated", "normals", "curvature", "nope"]
        ),
        "--size": st.one_of(
            st.tuples(st.integers(-1, 40), st.integers(-1, 40)).map(lambda t: f"{t[0]}x{t[1]}"),
            st.sampled_from(["16000x16000", "5000x5000", "x", "abc", "0", "1x1"]),
        ),
        "--sigma": _floats_text(),
        "--scale": _floats_text(),
        "--yaw": _floats_text(),
        "--pitch": _floats_text(),
        "--samples": st.sampled_from(["-1", "0", "1", "2", "4", "5", "9", "81", "x"]),
        "--light": st.one_of(st.tuples(_floats_text(), _floats_text()).map(",".join), _floats_text()),
        "--background": st.sampled_from(["0", "1", "0.5", "5", "-1", "1,0,0", "1,0", "none", "nan", "x"]),
        "--arm": st.sampled_from(
            [
                "convexity",
                "relief",
                "colorcode",
                "nope",
                str(tmp / "arm.png"),
                str(tmp / "bad.png"),
                str(tmp / "missing.png"),
            ]
        ),
        "--toon": st.sampled_from(["detail", "smooth", "nope", str(tmp / "arm.png"), str(tmp / "bad.png")]),
        "--contrast": _floats_text(),
        "--temperature": _floats_text(),
        "--scales": st.sampled_from(["0", "1", "2", "-1", "9", "100", "x"]),
        "--projection": st.sampled_from(["perspective", "orthographic", "fisheye"]),
    }
    for flag in draw(st.lists(st.sampled_from(sorted(flags)), max_size=5, unique=True)):
        argv += [flag, draw(flags[flag])]
    if "--size" not in argv:
        argv += ["--size", "24x16"]  # small, so the commands that pass stay fast
    return argv, out


def _fixture_files(tmp: Path) -> None:
    from torch_arelief.gbuffer import GBuffer

    gb = _analytic_gbuffer((12, 16))
    GBuffer.save(gb, tmp / "good.npz")
    GBuffer.save(
        ar.GBuffer.from_tensors(torch.full((3, 12, 16), math.nan), mask=torch.ones(1, 12, 16)), tmp / "nan.npz"
    )
    np.savez(tmp / "int.npz", normal=np.zeros((1, 3, 4, 4), np.int32), mask=np.ones((1, 1, 4, 4), np.int32))
    np.savez(tmp / "shape.npz", normal=np.zeros((3, 4)), mask=np.ones((1, 1, 4, 4)))
    (tmp / "bad.npz").write_bytes(b"PK\x03\x04 not really a zip")
    (tmp / "loop.npz").symlink_to(tmp / "loop.npz")
    (tmp / "good.obj").write_bytes(OBJ)
    (tmp / "latin1.obj").write_bytes(b"# caf\xe9\n" + OBJ)
    (tmp / "bad.obj").write_bytes(b"\x00\xff garbage\n")
    (tmp / "x.xyz").write_bytes(b"1 2 3\n")
    ar.ARM.preset("relief", size=8).save(tmp / "arm.png")
    (tmp / "bad.png").write_bytes(b"not a png")


@pytest.mark.usefixtures("fast_raster")
def test_fuzz_cli_render() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        _fixture_files(tmp)

        @fuzz_cli
        @given(st.data())
        def prop(data: st.DataObject) -> None:
            argv, out = data.draw(render_argv(tmp))
            if out.is_file():
                out.unlink()
            _cli_contract(argv, out)

        prop()


@pytest.mark.usefixtures("fast_raster")
def test_fuzz_cli_other_commands() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        _fixture_files(tmp)
        out_names = st.sampled_from(["o.png", "o", "o.npz", "o.jpg", "sub/o.png", "sub/o.npz", ".", "good.npz"])

        @fuzz_cli
        @given(
            st.sampled_from(["arm", "gbuffer", "export", "nope"]),
            out_names,
            st.lists(
                st.sampled_from(["--size", "--samples", "--scales", "--opset", "--styles", "--yaw"]),
                max_size=3,
                unique=True,
            ),
            st.sampled_from(["convexity", "relief", "nope", "colorcode"]),
            st.lists(
                st.sampled_from(
                    ["-1", "0", "2", "16", "40", "99", "1000000000", "nan", "x", "cel,nope", "24x16", "17"]
                ),
                min_size=3,
                max_size=3,
            ),
        )
        def prop(cmd: str, out_name: str, flags: list[str], preset: str, values: list[str]) -> None:
            out = tmp / out_name
            argv = [cmd] + ([preset] if cmd == "arm" else []) + ["-o", str(out)]
            for flag, value in zip(flags, values):
                if cmd == "export" and flag == "--opset" and value.lstrip("-").isdigit():
                    value = str(99 if int(value) > 16 else -1)  # a valid opset would export for seconds
                argv += [flag, value]
            if cmd == "export" and "--opset" not in flags:
                argv += ["--opset", "99"]
            if out.is_file() and out.name != "good.npz":
                out.unlink()
            _cli_contract(argv, out if cmd != "export" else None)

        prop()
