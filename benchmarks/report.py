"""Render benchmarks/results.json as the README's Markdown performance section.

make bench && python -m benchmarks.report
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results.json"


def _f(v: Any, nd: int = 1) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def render(data: dict[str, Any]) -> str:
    m = data["machine"]
    rows = data["rows"]
    out = [
        f"Measured by `make bench` on {m['cpu']}, {m['cores']} cores, torch {m['torch']}, numba {m['numba']}, "
        f"onnxruntime {m.get('onnxruntime', '–')}, float32, batch 1, medians of {data['config']['repeats']} interleaved rounds "
        f"({m['date'][:10]}; 1-minute load {m['load_avg_1min']:.2f}). Times in ms.",
        "",
        "| size | sigma | layer (fused) | layer, reference backend | naive kornia chain | speed-up vs naive | x floor | layer, back to back | x floor, back to back |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    floors = {r["size"]: (r["ms"], r.get("warm_ms")) for r in rows if r["row"].startswith("floor")}
    for r in rows:
        if r["row"].startswith("layer ("):
            out.append(
                f"| {r['size']}² | {_f(r['sigma'], 0)} | {_f(r['ms'])} | {_f(r.get('ref_backend_ms'))} | "
                f"{_f(r.get('naive_ms'))} | {_f(r.get('speedup_vs_naive'))}× | {_f(r.get('x_floor'))}× | "
                f"{_f(r.get('warm_ms'))} | {_f(r.get('x_floor_warm'))}× |"
            )
    out += [
        "",
        "Memory-bound floor (one pass reading normal, convexity, mask, writing one channel), "
        "interleaved / back to back: "
        + ", ".join(f"{s}²: {_f(v, 2)} / {_f(w, 2)} ms" for s, (v, w) in floors.items())
        + ".",
        "",
    ]
    fb = [r for r in rows if r["row"].startswith("forward+backward")]
    if fb:
        out += [
            "| forward + backward (grads to normals and ARM), 1024² | sigma | fwd+bwd | training forward | ratio | inference forward (fused) |",
            "|---|---|---|---|---|---|",
        ]
        for r in fb:
            out.append(
                f"| | {_f(r['sigma'], 0)} | {_f(r['ms'])} | {_f(r['forward_ms'])} | {_f(r['x_forward'], 2)}× | "
                f"{_f(r.get('inference_forward_ms'))} |"
            )
        out.append("")
    onnx = next((r for r in rows if r["row"] == "bench_onnx" and r.get("result")), None)
    if onnx:
        out += render_onnx(onnx["result"])
    gb = next((r for r in rows if r["row"] == "bench_gbuffer" and r.get("result")), None)
    if gb:
        g = gb["result"]
        out.append(
            f"G-buffer pass ({g['renderer']}, {g['faces']:,} triangles, {g['size']}², read back into torch): "
            f"{_f(g['full_ms'])} ms against {_f(g['bare_ms'])} ms for a bare moderngl pass rendering only "
            f"depth and normals ({_f(g['ratio'], 2)}×)."
        )
    sm = next((r for r in rows if r["row"] == "bench_smoothing" and r.get("result")), None)
    if sm:
        parts = [f"{x['vertices']:,} vertices: {_f(x['incremental_ms'] / 1000, 2)} s" for x in sm["result"]["rows"]]
        out.append(f"Multi-scale normal smoothing for exaggerated shading (armadillo, 4 scales): {'; '.join(parts)}.")
    desc = {r["row"]: r for r in rows if r.get("group") == "descriptor"}
    if "ApparentRelief (fused)" in desc:
        d, c = desc["ApparentRelief (fused)"], desc.get("CelShading (fused)", {})
        comp = desc.get("ApparentRelief (composed: fast L + torch ops)", {})
        out.append(
            f"Descriptor layer `ApparentRelief` (S itself), {d['size']}², σ {d['sigma']:g}, same rounds: "
            f"{_f(d['ms'])} ms fused against {_f(c.get('ms'))} ms for the fused `CelShading` "
            f"({_f(d['x_cel'], 2)}×); composed from the fast curvedness and torch ops {_f(comp.get('ms'))} ms "
            f"({_f(comp.get('x_cel'), 2)}×)."
        )
    acc = [r for r in rows if "rel_err" in r]
    if acc:
        out.append(
            "Fast path against the reference, max |ΔL| / range(L): "
            + ", ".join(
                f"σ {r['sigma']:g}: {r['rel_err']:.1e}{' (two-level)' if r.get('two_level') else ''}" for r in acc
            )
            + "."
        )
    out += ["", "| target | value | limit | holds |", "|---|---|---|---|"]
    for t in data.get("targets", []):
        out.append(f"| {t['target']} | {_f(t['value'], 3)} | {t['op']} {t['limit']} | {_f(t['pass'])} |")
    return "\n".join(out)


def render_onnx(res: dict[str, Any]) -> list[str]:
    """The onnxruntime tables of benchmarks/bench_onnx.py (Markdown lines)."""
    out: list[str] = []
    if res.get("rows"):
        out += [
            "| onnxruntime vs torch, per frame | size | threads | torch eager (fused) | traced export | "
            "runtime graph, extended | runtime graph, all | runtime / torch | speed-up vs traced |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in res["rows"]:
            cpu = "cpu_speedup_vs_traced" in r
            out.append(
                f"| {r['style']} | {r['size']}² | {r['threads']} | {_f(r['torch_eager_ms'])} | "
                f"{_f(r['traced_extended_ms'])} | {_f(r['runtime_extended_ms'])} | {_f(r['runtime_all_ms'])} | "
                f"{_f(r['runtime_vs_torch'])}×"
                + (f" (CPU {_f(r['cpu_runtime_vs_torch'])}×)" if cpu else "")
                + f" | {_f(r['speedup_vs_traced'])}×"
                + (f" (CPU {_f(r['cpu_speedup_vs_traced'])}×)" if cpu else "")
                + " |"
            )
        out.append("")
    if res.get("sweep"):
        out += [
            "| style | size | threads | torch eager | traced export | runtime graph | runtime, ARM input | "
            "runtime / torch | ARM input / torch | speed-up vs traced |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in res["sweep"]:
            out.append(
                f"| {r['style']} | {r['size']}² | {r['threads']} | {_f(r['torch_eager_ms'])} | "
                f"{_f(r['traced_ms'])} | {_f(r['runtime_ms'])} | {_f(r['runtime_arm_input_ms'])} | "
                f"{_f(r['runtime_vs_torch'])}× | {_f(r['arm_input_vs_torch'])}× | {_f(r['speedup_vs_traced'])}× |"
            )
        out.append("")
    if res.get("startup"):
        out.append(
            "Session start-up, load to first frame ("
            + ", ".join(
                f"{r['style']} {r['size']}²: traced {_f(r['traced_first_frame_ms'], 0)} ms, runtime graph "
                f"{_f(r['runtime_first_frame_ms'], 0)} ms, saved optimised {_f(r['runtime_saved_optimised_first_frame_ms'], 0)} ms"
                for r in res["startup"]
            )
            + ")."
        )
    for r in res.get("profile", []):
        top = ", ".join(f"{k} {_f(v)}" for k, v in list(r["ops_ms"].items())[:6])
        nodes = f" ({r['nodes']} nodes)" if "nodes" in r else ""
        out.append(
            f"Profile of the {r['graph']} {r['style']} graph at {r['size']}², {r['threads']} threads "
            f"(onnxruntime's profiler, ms per frame by operator): {_f(r['total_ms'])} ms in nodes{nodes}; {top}."
        )
    for r in res.get("compile", []):
        out.append(
            f"torch.compile (inductor, CPU) of {r['style']} at {r['size']}²: {_f(r['inductor_ms'])} ms against "
            f"{_f(r['eager_ms'])} ms eager ({_f(r['compiled_vs_eager'], 2)}×; compiling took {_f(r['compile_s'])} s)."
        )
    if res.get("startup") or res.get("compile") or res.get("profile"):
        out.append("")
    if res.get("targets"):
        out += ["| onnxruntime target | value | limit | holds |", "|---|---|---|---|"]
        for t in res["targets"]:
            holds = "-" if t["pass"] is None else ("yes" if t["pass"] else "no")
            out.append(f"| {t['target']} | {_f(t['value'])} | {t['op']} {t['limit']} | {holds} |")
        out.append("")
    return out


def main(argv: list[str] | None = None) -> int:
    path = Path(argv[0]) if argv else RESULTS
    print(render(json.loads(path.read_text())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
