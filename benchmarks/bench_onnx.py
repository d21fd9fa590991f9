"""onnxruntime against torch, per frame: the runtime-shaped export graphs, the traced graphs they replace.

    python -m benchmarks.bench_onnx [--quick]

* ``styles``: every style at 1024^2 with all cores: torch eager (``backend="auto"``:
  the fused numba kernels), the traced reference export (what ``export_onnx``
  wrote before), the runtime-shaped graph at ``ORT_ENABLE_EXTENDED`` and
  ``ORT_ENABLE_ALL`` (the default), and its ``strips=False`` form at
  ``EXTENDED`` (for runtimes without NCHWc); ratios to torch and to the traced graph.
* ``sweep``: cel and xtoon at 512^2, 1024^2, 2048^2, 1 and 2 threads, the ARM
  baked and as a graph input (``--arm-input``: the lookup table built inside
  the graph), with torch and the traced graph at the same thread count.
* ``startup``: load to first frame (1024^2) of a session: the traced graph, the
  runtime graph, and the runtime graph saved optimised (``save_optimized``)
  then loaded with ``optimization="none"``.
* ``profile`` (only when asked for): onnxruntime's profiler on each style of
  ``--styles``, ms per frame by operator type and the number of nodes, traced
  against runtime graph.
* ``compile``: ``torch.compile`` (inductor) of cel on the CPU through the
  reference backend against eager, with the compile time.

Medians of ``repeats`` interleaved rounds (every variant once per round) after
warm-up, so that the ratios of a row come from the same stretch of a noisy
machine; sessions use ``OnnxShader``'s defaults (no thread spinning).

Targets (``targets`` of the result, from the ``styles`` rows): cel at most
30 ms and at most 8x the fused torch path at 1024^2, every style at least 3x
faster than the traced export (the best of the runtime graph's two levels).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from benchmarks.harness import interleaved_ms, machine_info, set_threads


def _interleaved_wall_cpu(
    fns: dict[str, Any], repeats: int, warmup: int = 2
) -> tuple[dict[str, float], dict[str, float]]:
    """Medians of wall time and of this process's CPU time (all its threads), interleaved rounds.

    On a shared machine whose other tenants take the cores, wall time mostly
    measures them; CPU time per frame is what the frame itself costs, and its
    ratios between variants stay meaningful (both are reported).
    """
    import statistics

    for fn in fns.values():
        for _ in range(warmup):
            fn()
    wall: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(max(1, repeats)):
        for k, fn in fns.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            cpu[k].append((time.process_time() - c0) * 1e3)
            wall[k].append((time.perf_counter() - w0) * 1e3)
    return (
        {k: float(statistics.median(v)) for k, v in wall.items()},
        {k: float(statistics.median(v)) for k, v in cpu.items()},
    )


__all__ = ["bench_onnx"]

STYLES = ("cel", "descriptor", "lambert", "xtoon", "counter", "exaggerated")


def _gbuffer(size: int, scales: int = 0) -> Any:
    from torch_arelief import GBuffer

    y, x = torch.meshgrid(torch.linspace(-1, 1, size), torch.linspace(-1, 1, size), indexing="ij")
    r2 = x**2 + y**2
    m = (r2 < 0.8).float()
    bump = 0.1 * torch.sin(25 * x) * torch.cos(21 * y)
    n = torch.stack([x + bump, -y + bump, torch.sqrt((1 - r2).clamp_min(0.05))])
    n = (n / n.norm(dim=0, keepdim=True) * m)[None]
    d = torch.stack([torch.cos(3 * x), -torch.sin(3 * y).abs()])[None]
    d = torch.nn.functional.normalize(d, dim=1) * m
    extras = {}
    if scales:
        extras["smoothed_normals"] = n.repeat(1, scales + 1, 1, 1).contiguous()
    return GBuffer.from_tensors(n.contiguous(), convexity=d.contiguous(), mask=m[None, None].contiguous(), **extras)


@contextlib.contextmanager
def _reference_backend() -> Iterator[None]:
    """Make ``backend="auto"`` pick the reference (kornia) path for a while."""
    from torch_arelief import _fast

    saved = _fast.fast_applicable
    _fast.fast_applicable = lambda *args, **kwargs: False
    try:
        yield
    finally:
        _fast.fast_applicable = saved


def _feed(shader: Any, g: Any, module: Any) -> dict[str, Any]:
    feed = {}
    for name in shader.inputs:
        if name == "arm":
            feed[name] = module.arm.texture.detach().numpy()
        elif hasattr(g, name):
            feed[name] = getattr(g, name).numpy()
        else:
            feed[name] = g.extras[name].numpy()
    return feed


class _Models:
    """Exported models, once per (style, graph, arm_input)."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.paths, self.modules = tmp, {}, {}

    def module(self, style: str) -> Any:
        from torch_arelief.pipeline import build_shader

        if style not in self.modules:
            self.modules[style] = build_shader(style).eval()
        return self.modules[style]

    def path(self, style: str, graph: str, arm_input: bool = False, strips: bool = True) -> Path:
        from torch_arelief.onnx import _export

        key = (style, graph, arm_input, strips)
        if key not in self.paths:
            self.paths[key] = _export(
                self.module(style),
                self.tmp / f"{style}-{graph}-{int(arm_input)}-{int(strips)}.onnx",
                graph=graph,
                arm_input=arm_input,
                strips=strips,
            )
        return self.paths[key]


def _scales(style: str) -> int:
    from torch_arelief.geometry.smoothing import DEFAULT_NUM_SCALES

    return DEFAULT_NUM_SCALES if style == "exaggerated" else 0  # build_shader's default


def _styles_rows(
    models: _Models, styles: tuple[str, ...], size: int, threads: int, repeats: int
) -> list[dict[str, Any]]:
    """Every style at one size: wall and CPU time of torch, the traced and the runtime graphs."""
    from torch_arelief.onnx import OnnxShader

    set_threads(threads)
    rows = []
    for style in styles:
        module = models.module(style)
        g = _gbuffer(size, _scales(style))
        sess = {
            "traced_extended": OnnxShader(
                models.path(style, "traced"), threads=threads, optimization="extended", output="numpy"
            ),
            "runtime_extended": OnnxShader(
                models.path(style, "runtime"), threads=threads, optimization="extended", output="numpy"
            ),
            "runtime_all": OnnxShader(
                models.path(style, "runtime"), threads=threads, optimization="all", output="numpy"
            ),
            # what runtimes without NCHWc (onnxruntime-web) get: export_onnx(strips=False), extended
            "runtime_nostrips_extended": OnnxShader(
                models.path(style, "runtime", strips=False), threads=threads, optimization="extended", output="numpy"
            ),
        }
        feeds = {k: _feed(s, g, module) for k, s in sess.items()}
        fns = {"torch_eager": lambda: module(g)}
        fns.update({k: (lambda s=s, f=feeds[k]: s(**f)) for k, s in sess.items()})
        with torch.no_grad():
            t, c = _interleaved_wall_cpu(fns, repeats)
            ref = module(g).numpy()
        # the same frame back to back (what a loop over frames sees; the interleaved rounds above
        # measure each frame right after the other variants' runs, and the targets use those)
        b2b = []
        for _ in range(max(3, repeats)):
            w0 = time.perf_counter()
            sess["runtime_all"](**feeds["runtime_all"])
            b2b.append((time.perf_counter() - w0) * 1e3)
        diff = float(abs(sess["runtime_all"](**feeds["runtime_all"]) - ref).max())
        best = min(t["runtime_extended"], t["runtime_all"])
        cbest = min(c["runtime_extended"], c["runtime_all"])
        rows.append(
            {
                "style": style,
                "size": size,
                "threads": threads,
                **{f"{k}_ms": v for k, v in t.items()},
                **{f"{k}_cpu_ms": v for k, v in c.items()},
                "runtime_vs_torch": best / t["torch_eager"],
                "speedup_vs_traced": t["traced_extended"] / best,
                "cpu_runtime_vs_torch": cbest / c["torch_eager"],
                "cpu_speedup_vs_traced": c["traced_extended"] / cbest,
                "runtime_all_back_to_back_ms": float(statistics.median(b2b)),
                "max_abs_diff_vs_torch": diff,
            }
        )
    return rows


def _sweep_rows(
    models: _Models, styles: tuple[str, ...], sizes: list[int], threads_list: list[int], repeats: int
) -> list[dict[str, Any]]:
    from torch_arelief.onnx import OnnxShader

    rows = []
    for threads in threads_list:
        set_threads(threads)
        for style in styles:
            module = models.module(style)
            sess = {
                "runtime_ms": OnnxShader(models.path(style, "runtime"), threads=threads, output="numpy"),
                "runtime_arm_input_ms": OnnxShader(
                    models.path(style, "runtime", True), threads=threads, output="numpy"
                ),
                "traced_ms": OnnxShader(models.path(style, "traced"), threads=threads, output="numpy"),
            }
            for size in sizes:
                g = _gbuffer(size, _scales(style))
                feeds = {k: _feed(s, g, module) for k, s in sess.items()}
                fns = {"torch_eager_ms": lambda: module(g)}
                fns.update({k: (lambda s=s, f=feeds[k]: s(**f)) for k, s in sess.items()})
                # the traced graph is slow: fewer of its rounds at 2048^2
                counts = {"traced_ms": max(2, repeats // 2)} if size >= 2048 else None
                with torch.no_grad():
                    if counts:  # fewer traced rounds: only wall times
                        t, c = interleaved_ms(fns, repeats, warmup=1, counts=counts), {}
                    else:
                        t, c = _interleaved_wall_cpu(fns, repeats, warmup=1)
                rows.append(
                    {
                        "style": style,
                        "size": size,
                        "threads": threads,
                        **t,
                        **{k.replace("_ms", "_cpu_ms"): v for k, v in c.items()},
                        "runtime_vs_torch": t["runtime_ms"] / t["torch_eager_ms"],
                        "arm_input_vs_torch": t["runtime_arm_input_ms"] / t["torch_eager_ms"],
                        "speedup_vs_traced": t["traced_ms"] / t["runtime_ms"],
                    }
                )
    return rows


def _startup_rows(models: _Models, styles: tuple[str, ...], size: int, threads: int) -> list[dict[str, Any]]:
    from torch_arelief.onnx import OnnxShader

    rows = []
    for style in styles:
        module = models.module(style)
        g = _gbuffer(size, _scales(style))
        row: dict[str, Any] = {"style": style, "size": size, "threads": threads}
        saved = models.tmp / f"{style}-optimised.onnx"
        OnnxShader(models.path(style, "runtime"), threads=threads, save_optimized=saved)
        for label, path, kw in (
            ("traced", models.path(style, "traced"), {}),
            ("runtime", models.path(style, "runtime"), {}),
            ("runtime_saved_optimised", saved, {"optimization": "none"}),
        ):
            best = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                s = OnnxShader(path, threads=threads, output="numpy", **kw)
                s(**_feed(s, g, module))
                best = min(best, (time.perf_counter() - t0) * 1e3)
            row[f"{label}_first_frame_ms"] = best
        rows.append(row)
    return rows


def profile_ops(
    path: Path | str, feed: dict[str, Any], threads: int, runs: int = 5, optimization: str = "extended"
) -> dict[str, float]:
    """Where a frame's time goes: onnxruntime's profiler (``enable_profiling``), ms per frame by operator type.

    Nodes inside an ``If`` are counted by their own type (the ``If`` itself is left out).
    """
    import onnxruntime as ort

    from torch_arelief.onnx import session_options

    opts = session_options(threads=threads, optimization=optimization)
    with tempfile.TemporaryDirectory() as tmp:
        opts.enable_profiling = True
        opts.profile_file_prefix = str(Path(tmp) / "profile")
        sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        sess.run(None, feed)  # warm-up: the first event of every node is dropped below
        for _ in range(runs):
            sess.run(None, feed)
        events = json.loads(Path(sess.end_profiling()).read_text())
    per_op: dict[str, float] = {}
    seen: set[str] = set()
    for e in sorted((e for e in events if e.get("cat") == "Node"), key=lambda e: e["ts"]):
        if not e["name"].endswith("_kernel_time") or e["args"].get("op_name") == "If":
            continue
        if e["name"] not in seen:
            seen.add(e["name"])
            continue
        per_op[e["args"]["op_name"]] = per_op.get(e["args"]["op_name"], 0.0) + e["dur"] / 1e3
    return {k: v / runs for k, v in sorted(per_op.items(), key=lambda kv: -kv[1])}


def _profile_rows(models: _Models, styles: tuple[str, ...], size: int, threads: int) -> list[dict[str, Any]]:
    import onnx

    from torch_arelief.onnx import OnnxShader

    rows = []
    for style in styles:
        module = models.module(style)
        g = _gbuffer(size, _scales(style))
        for graph in ("traced", "runtime"):
            path = models.path(style, graph)
            feed = _feed(OnnxShader(path, threads=threads), g, module)
            # each graph at the level the styles table reports as its own: the traced one at EXTENDED,
            # the runtime one at OnnxShader's default (ALL, the NCHWc kernels)
            ops = profile_ops(path, feed, threads, optimization="extended" if graph == "traced" else "all")
            model = onnx.load(str(path))
            # nodes of the frame: the graph's, with the If's finite branch instead of the If
            nodes = [n for n in model.graph.node if n.op_type != "If"]
            nodes += [
                x
                for n in model.graph.node
                if n.op_type == "If"
                for a in n.attribute
                if a.name == "then_branch"
                for x in a.g.node
            ]
            rows.append(
                {
                    "style": style,
                    "graph": graph,
                    "size": size,
                    "threads": threads,
                    "total_ms": sum(ops.values()),
                    "nodes": len(nodes),
                    "ops_ms": ops,
                }
            )
    return rows


def _targets(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []

    def add(name: str, value: float | None, limit: float, op: str) -> None:
        ok = None if value is None else (value >= limit if op == ">=" else value <= limit)
        out.append({"target": name, "value": value, "op": op, "limit": limit, "pass": ok})

    for r in rows:
        best = min(r["runtime_extended_ms"], r["runtime_all_ms"])
        if r["style"] == "cel":
            add(f"onnxruntime cel ms ({r['size']}^2, {r['threads']} threads)", best, 30.0, "<=")
            add(f"onnxruntime cel / torch fused ({r['size']}^2)", r["runtime_vs_torch"], 8.0, "<=")
        add(f"onnxruntime {r['style']}: speed-up vs traced export ({r['size']}^2)", r["speedup_vs_traced"], 3.0, ">=")
    return out


def _compile_rows(size: int, threads: int, repeats: int) -> list[dict[str, Any]]:
    from torch_arelief.pipeline import build_shader

    set_threads(threads)
    module = build_shader("cel").eval()
    g = _gbuffer(size)
    with torch.no_grad(), _reference_backend():
        comp = torch.compile(module, fullgraph=True)
        t0 = time.perf_counter()
        out = comp(g)
        compile_s = time.perf_counter() - t0
        t = interleaved_ms({"eager": lambda: module(g), "compiled": lambda: comp(g)}, repeats)
        diff = float((out - module(g)).abs().max())
    return [
        {
            "style": "cel (reference backend)",
            "size": size,
            "threads": threads,
            "eager_ms": t["eager"],
            "inductor_ms": t["compiled"],
            "compiled_vs_eager": t["compiled"] / t["eager"],
            "compile_s": compile_s,
            "max_abs_diff": diff,
        }
    ]


def bench_onnx(
    quick: bool = False,
    repeats: int = 7,
    parts: tuple[str, ...] = ("styles", "sweep", "startup", "compile"),
    styles: tuple[str, ...] = STYLES,
    threads: int | None = None,
) -> dict[str, Any]:
    cores = set_threads()
    main_threads = threads or cores
    main_size = 96 if quick else 1024
    out: dict[str, Any] = {"benchmark": "onnxruntime vs torch", "quick": quick, "threads": cores}
    with tempfile.TemporaryDirectory() as tmp:
        models = _Models(Path(tmp))
        if "styles" in parts:
            out["rows"] = _styles_rows(models, ("cel",) if quick else styles, main_size, main_threads, repeats)
        if "sweep" in parts:
            out["sweep"] = _sweep_rows(
                models,
                ("cel",) if quick else ("cel", "xtoon"),
                [64] if quick else [512, 1024, 2048],
                [1] if quick else sorted({1, min(2, cores)}),
                repeats,
            )
        if "startup" in parts:
            out["startup"] = _startup_rows(models, ("cel",) if quick else ("cel", "xtoon"), main_size, cores)
        if "profile" in parts:
            out["profile"] = _profile_rows(models, ("cel",) if quick else styles, main_size, cores)
        if "compile" in parts and not quick:
            out["compile"] = _compile_rows(512, cores, repeats)
    set_threads(cores)
    cel = next((r for r in out.get("rows", []) if r["style"] == "cel"), None)
    out["ms"] = None if cel is None else min(cel["runtime_extended_ms"], cel["runtime_all_ms"])
    if out.get("rows") and not quick:
        out["targets"] = _targets(out["rows"])
    out["size"] = main_size
    out["machine"] = machine_info()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--parts", default="styles,sweep,startup,compile")
    p.add_argument("--styles", default=",".join(STYLES))
    p.add_argument("--threads", type=int, default=None, help="threads of the styles part (default: all cores)")
    p.add_argument("--out", default=None, help="also write the result as JSON there")
    a = p.parse_args(argv)
    res = bench_onnx(
        quick=a.quick,
        repeats=a.repeats,
        parts=tuple(a.parts.split(",")),
        styles=tuple(a.styles.split(",")),
        threads=a.threads,
    )
    for part in ("rows", "sweep", "startup", "profile", "compile", "targets"):
        for r in res.get(part, []):
            print(part, json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()}))
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=2, default=str) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
