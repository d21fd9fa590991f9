"""The runtime-shaped ONNX graphs (torch_arelief._onnx_graph) and OnnxShader's session and model checks.

Parity of every style through these graphs is tests/test_onnx.py (the export picks
them automatically); here: that they are the graphs written for the runtime, the
non-finite path inside their ``If``, the configurations beyond the defaults, and
the typed errors of :class:`OnnxShader`.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_onnx import PARITY, SOFT, _bumpy_gbuffer, _feed, _torch_out, exaggerated_bounds

from torch_arelief import ARM
from torch_arelief.errors import DeviceError, DTypeError, ModelMismatchError, ParameterError, ProviderError, ShapeError
from torch_arelief.onnx import OnnxShader, _export, export_onnx
from torch_arelief.pipeline import build_shader

onnx = pytest.importorskip("onnx", reason="needs the 'onnx' extra: pip install 'torch_arelief[onnx]'")
pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra: pip install 'torch_arelief[onnx]'")

SIZE = (32, 40)


def _nodes(model) -> list:
    nodes = []
    for node in model.graph.node:
        nodes.append(node)
        for attr in node.attribute:
            if attr.g is not None:
                nodes += list(attr.g.node)
    return nodes


def _ops(model) -> list[str]:
    return [n.op_type for n in _nodes(model)]


@pytest.fixture(scope="module")
def outdir(tmp_path_factory: pytest.TempPathFactory):
    return tmp_path_factory.mktemp("onnx_runtime")


@pytest.mark.parametrize("key", ["cel", "xtoon", "exaggerated-gbuffer", "lambert", "relief"])
def test_runtime_graph_is_chosen_and_runtime_shaped(outdir, key: str) -> None:
    module = SOFT[key]().eval()
    path = export_onnx(module, outdir / f"{key}.onnx", example_size=SIZE)
    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    assert props["torch_arelief.graph"] == "runtime"
    ops = _ops(model)
    # none of the operators the profile found slow, and no shape arithmetic on the image path
    for slow in ("GridSample", "Pad", "Expand", "ConstantOfShape"):
        assert slow not in ops, (key, slow)
    # a Shape only gives a Reshape its target (the flat GatherElements lookup back to (B, 1, H, W)) or,
    # sliced to the height, the row indices of the curvedness strips: no arithmetic on image tensors
    nodes = _nodes(model)
    shapes = {o for n in nodes if n.op_type == "Shape" for o in n.output}
    for n in nodes:
        for j, i in enumerate(n.input):
            if i in shapes:
                assert (n.op_type == "Reshape" and j == 1) or (n.op_type == "Slice" and j == 0), (key, n.op_type)
    # float32 data throughout (integers only for axes, shapes and index bounds)
    assert {t.data_type for t in model.graph.initializer} <= {
        onnx.TensorProto.FLOAT,
        onnx.TensorProto.INT64,
        onnx.TensorProto.INT32,
    }
    # one If for the whole frame: the non-finite policy and the descriptor's containment in its exact branch
    assert ops.count("If") == 1
    if key in ("cel", "xtoon"):
        # the lookups are GatherElements; a Gather only copies whole rows (the curvedness strips) or
        # planes (channels of computed images), never reads a lookup table (an initialiser) per pixel
        assert "GatherElements" in ops
        inits = {i.name for i in model.graph.initializer}
        gathers = [n for n in nodes if n.op_type == "Gather"]
        assert gathers and not any(n.input[0] in inits for n in gathers)
    dims = [d.dim_param for d in model.graph.input[0].type.tensor_type.shape.dim]
    assert dims[0] == "batch" and dims[2:] == ["height", "width"]


@pytest.mark.numerics
@pytest.mark.parametrize("key", ["cel", "relief", "curvedness", "xtoon"])
def test_nonfinite_inputs_take_the_exact_branch(outdir, key: str) -> None:
    """NaN/inf normals and convexity: the per-pixel containment of the reference, inside the If."""
    module = SOFT[key]().eval()
    shader = OnnxShader(export_onnx(module, outdir / f"nf-{key}.onnx", example_size=SIZE))
    gb = _bumpy_gbuffer(2, 29, 35, seed=5)
    if key != "xtoon":
        # (xtoon lights with the raw normal: torch's grid_sample reads a clamped texel at a NaN
        # tone where the Gather lookup gives NaN; only the descriptor's containment is the contract)
        gb.normal[0, :, 10, 12] = float("nan")
        gb.normal[1, 1, 20, 5] = float("inf")
    gb.convexity[0, 0, 14, 17] = float("-inf")
    gb.convexity[1, 1, 3, 30] = float("nan")
    ref = _torch_out(module, gb)
    out = shader(**_feed(shader, gb, module))
    both = torch.isfinite(ref)
    assert torch.equal(both, torch.isfinite(out))
    assert (out[both] - ref[both]).abs().max().item() <= PARITY  # derived in tests/test_onnx.py
    if key in ("relief", "curvedness"):
        assert both.all()  # the descriptor contains them: nothing non-finite comes out


@pytest.mark.numerics
@pytest.mark.parametrize("key", ["cel", "xtoon", "exaggerated-gbuffer"])
def test_nonfinite_mask_takes_the_exact_branch(outdir, key: str) -> None:
    """A NaN/inf mask (also under a zero normal, where m n = NaN * 0 stands for both in the If's
    condition) is background there, as the torch policy makes it; the rest matches torch."""
    module = SOFT[key]().eval()
    shader = OnnxShader(export_onnx(module, outdir / f"nfm-{key}.onnx", example_size=SIZE))
    scales = getattr(module, "num_scales", 0) if "gbuffer" in key else 0
    gb = _bumpy_gbuffer(2, 29, 35, scales=scales, seed=7)
    gb.mask[0, 0, 12, 14] = float("nan")
    gb.mask[1, 0, 0, 0] = float("inf")  # a background pixel: its normal is 0
    assert gb.normal[1, :, 0, 0].abs().sum() == 0
    ref = _torch_out(module, gb)
    out = shader(**_feed(shader, gb, module))
    assert torch.isfinite(ref).all() and torch.isfinite(out).all()
    tol = exaggerated_bounds(module.contrast)[1] if hasattr(module, "contrast") else PARITY  # tests/test_onnx.py
    assert (out - ref).abs().max().item() <= tol


def test_nonfinite_light_input_runs(outdir) -> None:
    """A NaN light (a graph input) sends the frame down the exact branch, whose lookups clamp the
    cell index: the frame comes out (NaN where lit, as the NaN light makes it), no index error."""
    module = SOFT["xtoon"]().eval()
    path = _export(module, outdir / "nfl-xtoon.onnx", example_size=SIZE, light_input=True, graph="runtime")
    shader = OnnxShader(path)
    gb = _bumpy_gbuffer(1, 29, 35, seed=3)
    feed = _feed(shader, gb, module)
    feed["light"] = np.array([np.nan, 0.0, 1.0], np.float32)
    out = shader(**feed)
    assert tuple(out.shape[2:]) == (29, 35)
    assert not torch.isfinite(torch.as_tensor(out)[:, :, gb.mask[0, 0] > 0]).all()


VARIANTS = {
    "cel-rgba-no-background": lambda: build_shader(
        "cel",
        arm=ARM.preset("colorcode", 32).texture.new_ones(4, 16, 16).mul_(torch.linspace(0, 1, 16)),
        background=None,
    ),
    "cel-grey-on-colour": lambda: build_shader("cel", background=(0.2, 0.4, 0.6)),
    "descriptor-small-arm": lambda: build_shader("descriptor", arm=ARM.preset("colorcode", size=17)),
    "lambert-colour": lambda: build_shader("lambert").__class__(albedo=(1.0, 0.5, 0.25), ambient=0.2),
    "xtoon-signed-warm": lambda: build_shader("xtoon", toon="warm-cool").__class__(toon="warm-cool", tone="signed"),
    "counter-colours": lambda: build_shader("counter", temperature=0.1).__class__(
        temperature=0.1, colors=((0.1, 0.2, 0.3), 0.9)
    ),
    "exaggerated-no-arm": lambda: build_shader("exaggerated", num_scales=2).__class__(arm=None, num_scales=1),
}


@pytest.mark.numerics
@pytest.mark.parametrize("key", sorted(VARIANTS))
def test_runtime_variants_match_torch(outdir, key: str) -> None:
    module = VARIANTS[key]().eval()
    path = export_onnx(module, outdir / f"{key}.onnx", example_size=SIZE)
    assert onnx.load(str(path)).metadata_props and OnnxShader(path).metadata["torch_arelief.graph"] == "runtime"
    shader = OnnxShader(path)
    scales = getattr(module, "num_scales", 0) if getattr(module, "source", "") == "gbuffer" else 0
    gb = _bumpy_gbuffer(2, 27, 33, scales=scales, seed=2)
    ref = _torch_out(module, gb)
    out = shader(**_feed(shader, gb, module))
    assert out.shape == ref.shape and ref.std() > 1e-3
    tol = exaggerated_bounds(module.contrast)[1] if key.startswith("exaggerated") else PARITY  # tests/test_onnx.py
    assert (out - ref).abs().max().item() <= tol, key


@pytest.mark.numerics
def test_arm_input_builds_the_table_in_graph(outdir) -> None:
    """A 3-channel ARM fed at run time, of a size the export never saw, at an odd size and batch 2."""
    module = build_shader("descriptor").eval()
    shader = OnnxShader(export_onnx(module, outdir / "desc-arm.onnx", example_size=SIZE, arm_input=True))
    assert shader.metadata["torch_arelief.graph"] == "runtime"
    gb = _bumpy_gbuffer(2, 31, 45, seed=9)
    tex = ARM.preset("colorcode", size=23).paint((0.4, -0.2), 0.3, (0.0, 0.0, 1.0)).texture
    with torch.no_grad():
        ref = module(gb, arm=tex)
    out = shader(**{**_feed(shader, gb, module), "arm": tex.numpy()})
    assert (out - ref).abs().max().item() <= PARITY


@pytest.mark.numerics
def test_opset_16_and_fallback_to_the_traced_graph(outdir) -> None:
    module = build_shader("cel").eval()
    model = onnx.load(str(export_onnx(module, outdir / "cel16.onnx", example_size=SIZE, opset=16)))
    assert [o.version for o in model.opset_import if o.domain in ("", "ai.onnx")] == [16]
    # nearest-neighbour lookups are not written by the builder: they trace, and still match
    nearest = build_shader("cel").__class__(mode="nearest").eval()
    shader = OnnxShader(export_onnx(nearest, outdir / "cel-nearest.onnx", example_size=SIZE))
    assert shader.metadata["torch_arelief.graph"] == "traced"
    gb = _bumpy_gbuffer(1, 30, 30)
    assert (shader(**_feed(shader, gb, nearest)) - _torch_out(nearest, gb)).abs().max().item() <= PARITY
    with pytest.raises(ParameterError, match="graph"):
        _export(module, outdir / "x.onnx", graph="fast")


# --------------------------------------------------------------- OnnxShader
@pytest.fixture(scope="module")
def cel_model(outdir):
    return export_onnx(build_shader("cel"), outdir / "cel-shader.onnx", example_size=SIZE)


def test_session_settings_and_saved_optimised_model(cel_model, outdir) -> None:
    saved = outdir / "cel-optimised.onnx"
    shader = OnnxShader(cel_model, threads=1, save_optimized=saved)
    opts = shader.session.get_session_options()
    assert opts.intra_op_num_threads == 1
    assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "0"
    assert saved.is_file()
    fast = OnnxShader(saved, optimization="none", threads=1)
    gb = _bumpy_gbuffer(1, 24, 24)
    module = build_shader("cel")
    assert (fast(**_feed(fast, gb, module)) - shader(**_feed(shader, gb, module))).abs().max().item() <= 1e-6
    with pytest.raises(ParameterError, match="threads"):
        OnnxShader(cel_model, threads=0)
    with pytest.raises(ParameterError, match="optimization"):
        OnnxShader(cel_model, optimization="max")


def test_shader_rejects_models_of_another_style_or_contract(cel_model, outdir) -> None:
    with pytest.raises(ModelMismatchError, match="expected a model of style 'xtoon', got style 'cel'"):
        OnnxShader(cel_model, style="xtoon")
    assert OnnxShader(cel_model, style="cel").style == "cel"
    model = onnx.load(str(cel_model))
    onnx.helper.set_model_props(
        model, {**{p.key: p.value for p in model.metadata_props}, "torch_arelief.contract": "99"}
    )
    onnx.save(model, str(outdir / "future.onnx"))
    with pytest.raises(ModelMismatchError, match="contract 1.*got contract '99'"):
        OnnxShader(outdir / "future.onnx")
    plain = onnx.helper.make_model(
        onnx.helper.make_graph(
            [onnx.helper.make_node("Identity", ["x"], ["y"])],
            "plain",
            [onnx.helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1])],
            [onnx.helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1])],
        ),
        opset_imports=[onnx.helper.make_opsetid("", 18)],
    )
    plain.ir_version = 8
    onnx.save(plain, str(outdir / "plain.onnx"))
    with pytest.raises(ModelMismatchError, match="exported by torch_arelief"):
        OnnxShader(outdir / "plain.onnx")


def test_shader_rejects_bad_inputs_and_providers(cel_model) -> None:
    shader = OnnxShader(cel_model)
    module = build_shader("cel")
    ok = _feed(shader, _bumpy_gbuffer(1, 20, 22), module)
    with pytest.raises(ShapeError, match="convexity: expected a 4-D"):
        shader(**{**ok, "convexity": ok["convexity"][None]})
    with pytest.raises(DTypeError, match="mask: expected float32, got int64"):
        shader(**{**ok, "mask": ok["mask"].astype(np.int64)})
    with pytest.raises(DTypeError, match="float32"):
        shader(**{**ok, "normal": torch.from_numpy(ok["normal"]).half()})
    with pytest.raises(DeviceError, match="normal: expected a CPU tensor.*meta"):
        shader(**{**ok, "normal": torch.empty(1, 3, 20, 22, device="meta")})
    with pytest.raises(ShapeError, match="convexity: expected batch and size"):
        shader(**{**ok, "convexity": np.zeros((2, 2, 20, 22), np.float32)})
    import onnxruntime as ort

    if "CUDAExecutionProvider" not in ort.get_available_providers():
        with pytest.raises(ProviderError, match="CUDAExecutionProvider"):
            OnnxShader(cel_model, providers=["CUDAExecutionProvider"])
    with pytest.raises(ProviderError, match="NoSuchExecutionProvider"):
        OnnxShader(cel_model, providers=["NoSuchExecutionProvider"])


@pytest.mark.numerics
@pytest.mark.parametrize("optimization", ["extended", "all"])
def test_curvedness_strips_at_any_height(outdir, optimization: str) -> None:
    """The curvedness runs on row strips cut from the runtime height: heights that are no multiple
    of the strip count, shorter than it, or shorter than the Gaussian, at batch 2, at both levels
    (``all`` runs the strips through onnxruntime's NCHWc convolutions)."""
    module = SOFT["curvedness"]().eval()
    shader = OnnxShader(export_onnx(module, outdir / "curv-strips.onnx", example_size=SIZE), optimization=optimization)
    for h, w in ((1, 7), (2, 9), (3, 16), (5, 11), (30, 13), (41, 8)):
        gb = _bumpy_gbuffer(2, h, w, seed=h)
        ref = _torch_out(module, gb)
        out = shader(**_feed(shader, gb, module))
        assert out.shape == ref.shape == (2, 1, h, w)
        assert (out - ref).abs().max().item() <= PARITY, (h, w)
    assert ref.std() > 1e-3  # the last frame has relief to compare


@pytest.mark.numerics
def test_strips_false_writes_one_channel_convolutions(outdir) -> None:
    """``strips=False`` (runtimes without NCHWc): no row Gather, the same values; a bad value is typed."""
    module = SOFT["cel"]().eval()
    path = export_onnx(module, outdir / "cel-nostrips.onnx", example_size=SIZE, strips=False)
    model = onnx.load(str(path))
    # no row Gather (its indices are computed from the height); plane picks have constant indices
    inits = {i.name for i in model.graph.initializer}
    assert all(n.input[1] in inits for n in _nodes(model) if n.op_type == "Gather")
    assert {p.key: p.value for p in model.metadata_props}["torch_arelief.strips"] == "false"
    strip_model = onnx.load(str(export_onnx(module, outdir / "cel-strips.onnx", example_size=SIZE)))
    assert {p.key: p.value for p in strip_model.metadata_props}["torch_arelief.strips"] == "true"
    strip_inits = {i.name for i in strip_model.graph.initializer}
    assert any(n.op_type == "Gather" and n.input[1] not in strip_inits for n in _nodes(strip_model))
    assert any(
        n.op_type == "Conv" and any(a.name == "group" and a.i == 16 for a in n.attribute) for n in _nodes(strip_model)
    )
    shader = OnnxShader(path, optimization="extended")
    gb = _bumpy_gbuffer(2, 27, 33, seed=4)
    assert (shader(**_feed(shader, gb, module)) - _torch_out(module, gb)).abs().max().item() <= PARITY
    with pytest.raises(ParameterError, match="strips"):
        export_onnx(module, outdir / "bad.onnx", example_size=SIZE, strips="yes")
