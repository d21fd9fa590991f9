"""Run the benchmark suite: ``python -m benchmarks.run [--quick] [--out FILE]``.

Prints a table and writes ``benchmarks/results.json`` (machine, rows, targets).
Rows come from a registry of functions (:data:`ROWS`, :func:`register_row`);
another module adds its rows (e.g. onnxruntime) with ``@register_row("name")``.
Rows from other engineers' modules (``bench_gbuffer``, ``bench_smoothing``) are
imported lazily: a missing module is reported as "not available"; an error
inside one is printed in full and recorded, and the run goes on.

Speed targets are evaluated here (a pass/fail column), never in unit tests.
Quick mode uses small images and few repeats and its pass/fail values mean
nothing about speed.
"""

from __future__ import annotations

import argparse
import importlib
import json
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import bench_layers as BL
from .harness import machine_info, set_threads

__all__ = ["ROWS", "register_row", "run", "main"]

RESULTS = Path(__file__).resolve().parent / "results.json"
RESULTS_GPU = Path(__file__).resolve().parent / "results_gpu.json"

#: name -> function(config) returning a list of row dicts ({"row", "size", "sigma", "ms", ...}).
ROWS: dict[str, Callable[[dict[str, Any]], list[dict[str, Any]]]] = {}


def register_row(name: str) -> Callable[[Callable[[dict[str, Any]], list[dict[str, Any]]]], Any]:
    """Decorator adding a row function to the suite under ``name``."""

    def deco(fn: Callable[[dict[str, Any]], list[dict[str, Any]]]) -> Any:
        ROWS[name] = fn
        return fn

    return deco


def _config(quick: bool) -> dict[str, Any]:
    if quick:
        return {
            "quick": True,
            "sizes": [64, 96],
            "sigmas": [1.0, 8.0],
            "repeats": 2,
            "main_size": 96,
            "acc_size": 64,
            "acc_sigmas": [0.8, 8.0],
        }
    return {
        "quick": False,
        "sizes": [512, 1024, 2048],
        "sigmas": [1.0, 2.0, 4.0, 8.0],
        "repeats": 9,
        "main_size": 1024,
        "acc_size": 512,
        "acc_sigmas": [0.8, 1.0, 2.0, 4.0, 8.0],
    }


@register_row("layers")
def _layers(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    return BL.layer_rows(cfg["sizes"], cfg["sigmas"], cfg["repeats"])


@register_row("backward")
def _backward(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    return BL.backward_rows(cfg["main_size"], [1.0, 2.0, 8.0] if not cfg["quick"] else [2.0], cfg["repeats"])


@register_row("breakdown")
def _breakdown(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    return BL.lookup_rows(cfg["main_size"], cfg["repeats"])


@register_row("descriptor")
def _descriptor(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    return BL.descriptor_rows(cfg["main_size"], 2.0, cfg["repeats"])


@register_row("accuracy")
def _accuracy(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    return BL.accuracy_rows(cfg["acc_size"], cfg["acc_sigmas"])


@register_row("compile")
def _compile(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    if cfg["quick"]:
        return []
    return BL.compile_rows()


@register_row("image")
def _image(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    from . import bench_image

    return bench_image.speed_rows(cfg["main_size"] if cfg["quick"] else 1024, cfg["repeats"])


def _external(
    module: str, func: str | tuple[str, ...], call: Callable[[Any], dict[str, Any]]
) -> Callable[[dict[str, Any]], list[dict[str, Any]]]:
    funcs = (func,) if isinstance(func, str) else func

    def rows(cfg: dict[str, Any]) -> list[dict[str, Any]]:
        try:
            mod = importlib.import_module(f"benchmarks.{module}")
        except ModuleNotFoundError as exc:
            if exc.name not in (f"benchmarks.{module}", "benchmarks"):
                raise
            return [{"row": module, "size": None, "sigma": None, "ms": None, "status": "not available"}]
        fn = next((getattr(mod, f) for f in funcs if callable(getattr(mod, f, None))), None)
        if fn is None:
            return [
                {
                    "row": module,
                    "size": None,
                    "sigma": None,
                    "ms": None,
                    "status": f"not available (none of {funcs} in it)",
                }
            ]
        res = call(fn) if not cfg["quick"] else fn(quick=True, repeats=2)
        ms = res.get("full_ms", res.get("ms"))
        sub = res.get("rows")
        if ms is None and isinstance(sub, list) and sub and isinstance(sub[0], dict):
            ms = sub[0].get("incremental_ms")  # bench_smoothing: first mesh, incremental method
        return [{"row": module, "size": res.get("size"), "sigma": None, "ms": ms, "status": "ok", "result": res}]

    return rows


ROWS["gbuffer"] = _external("bench_gbuffer", "bench_gbuffer", lambda fn: fn(1024, 7, quick=False))
ROWS["smoothing"] = _external("bench_smoothing", ("bench_smoothing", "run"), lambda fn: fn(quick=False))
ROWS["onnxruntime"] = _external("bench_onnx", "bench_onnx", lambda fn: fn(quick=False))
ROWS["studio"] = _external("bench_studio", "bench_studio", lambda fn: fn(quick=False))
ROWS["batch"] = _external("bench_batch", "bench_batch", lambda fn: fn(quick=False))
ROWS["dynamic"] = _external("bench_dynamic", "bench_dynamic", lambda fn: fn(quick=False, out=fn.__globals__["OUT"]))


@register_row("train")
def _train(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    """U-Net training throughput (float32 / bfloat16), data pipeline views/s, fit_arm round trip."""
    from . import bench_train

    res = bench_train.bench_train(quick=cfg["quick"])
    tp = res["throughput"]
    rows = [
        {
            "row": f"train step U-Net {p}",
            "size": tp["size"],
            "sigma": None,
            "ms": tp[f"{p}_ms"],
            "images_per_s": tp[f"{p}_images_per_s"],
            "batch": tp["batch"],
        }
        for p in ("float32", "bfloat16")
    ]
    rows[-1]["max_err_rel_range"] = tp["bf16_max_abs_err_rel_range"]
    pl = res["pipeline"]
    rows += [
        {
            "row": f"rendered views, {k.split('_')[1]} workers",
            "size": pl["size"],
            "sigma": None,
            "ms": None,
            "views_per_s": v,
        }
        for k, v in pl.items()
        if k.endswith("views_per_s")
    ]
    fa = res["fit_arm"]
    for style in ("cel", "xtoon", "counter"):
        if style in fa:
            rows.append(
                {
                    "row": f"fit_arm round trip {style}",
                    "size": fa["size"],
                    "sigma": None,
                    "ms": fa[style]["seconds"] * 1e3,
                    **{k: v for k, v in fa[style].items() if k != "seconds"},
                }
            )
    return rows


def _find(rows: list[dict[str, Any]], name: str, size: Any = None, sigma: Any = None) -> dict[str, Any] | None:
    for r in rows:
        if r["row"] == name and (size is None or r.get("size") == size) and (sigma is None or r.get("sigma") == sigma):
            return r
    return None


def _targets(rows: list[dict[str, Any]], cfg: dict[str, Any]) -> list[dict[str, Any]]:
    size = cfg["main_size"] if cfg["main_size"] in cfg["sizes"] else cfg["sizes"][-1]
    lay = "layer (ApparentRelief+CelShading, auto)"
    out: list[dict[str, Any]] = []

    def add(name: str, value: float | None, limit: float, op: str) -> None:
        ok = None if value is None else (value >= limit if op == ">=" else value <= limit)
        out.append({"target": name, "value": value, "op": op, "limit": limit, "pass": ok})

    im = _find(rows, "image curvatures")
    if im:
        add(f"image curvatures / curvedness layer ({im['size']}^2, interleaved)", im["x_curvedness"], 1.5, "<=")

    s2 = _find(rows, lay, size, 2.0) or _find(rows, lay, size)
    add(
        f"layer speedup vs naive kornia chain ({size}^2, sigma {s2['sigma'] if s2 else '?'})",
        s2.get("speedup_vs_naive") if s2 else None,
        15.0,
        ">=",
    )
    add(f"layer / memory-bound floor ({size}^2, interleaved)", s2.get("x_floor") if s2 else None, 10.0, "<=")
    add(f"layer / memory-bound floor ({size}^2, both back to back)", s2.get("x_floor_warm") if s2 else None, 10.0, "<=")
    s1, s8 = _find(rows, lay, size, 1.0), _find(rows, lay, size, 8.0)
    add(f"layer time sigma 8 / sigma 1 ({size}^2)", s8["ms"] / s1["ms"] if s1 and s8 else None, 1.5, "<=")
    fb = [r for r in rows if r["row"].startswith("forward+backward")]
    fb2 = next((r for r in fb if r["sigma"] == 2.0), fb[0] if fb else None)
    add(
        f"forward+backward / forward ({size}^2, sigma {fb2['sigma'] if fb2 else '?'})",
        fb2["x_forward"] if fb2 else None,
        3.0,
        "<=",
    )
    desc = _find(rows, "ApparentRelief (fused)", size)
    if desc is not None:
        add(f"ApparentRelief / CelShading ({size}^2, sigma 2, same rounds)", desc["x_cel"], 1.2, "<=")
    from torch_arelief import _fast

    exact = [r["rel_err"] for r in rows if "rel_err" in r and not r.get("two_level")]
    approx = [r["rel_err"] for r in rows if "rel_err" in r and r.get("two_level")]
    add("fast (exact FIR) vs reference max err / range(L)", max(exact) if exact else None, 1e-4, "<=")
    if approx:
        add(
            "fast (two-level, sigma > 4) vs reference max err / range(L), documented bound",
            max(approx),
            _fast.TWO_LEVEL_ERROR_BOUND,
            "<=",
        )
    st = _find(rows, "bench_studio")
    if st and isinstance(st.get("result"), dict) and st["result"].get("paint"):
        res = st["result"]
        lo, hi = min(r["size"] for r in res["paint"]), max(r["size"] for r in res["paint"])
        for r in res["paint"]:
            if r["size"] == lo:
                add(
                    f"studio paint-to-frame ms ({lo}^2, brush {r['radius']}, {100 * r['redrawn']:.0f}% redrawn)",
                    r["paint_ms"],
                    16.0,
                    "<=",
                )
            if r["size"] == hi:
                add(
                    f"studio paint-to-frame / bare pass ({hi}^2, brush {r['radius']}, {100 * r['redrawn']:.0f}% redrawn)",
                    r["x_floor"],
                    1.5,
                    "<=",
                )
        v = res.get("view") or {}
        add(
            f"studio view change ms ({v.get('triangles', '?')} triangles, {v.get('size', '?')}^2, HTTP)",
            v.get("http_ms"),
            500.0,
            "<=",
        )
    gb = _find(rows, "bench_gbuffer")
    if gb and isinstance(gb.get("result"), dict) and gb["result"].get("ratio") is not None:
        add("G-buffer pass / bare moderngl pass", gb["result"]["ratio"], 1.5, "<=")
    return out


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}" if (abs(v) < 1e-2 and v != 0) else f"{v:.{nd}f}"
    return str(v)


def _print(rows: list[dict[str, Any]], targets: list[dict[str, Any]], machine: dict[str, Any]) -> None:
    print(
        f"# {machine['cpu']}, {machine['cores']} cores, torch {machine['torch']} ({machine['torch_threads']} threads), "
        f"numba {machine['numba']}, kornia {machine['kornia']}, load {machine['load_avg_1min']:.2f}, {machine['date']}"
    )
    hdr = f"{'row':44s} {'size':>5s} {'sigma':>5s} {'ms':>9s}  ratios / notes"
    print(hdr)
    print("-" * len(hdr))
    skip = {"row", "size", "sigma", "ms", "result"}
    for r in rows:
        notes = ", ".join(f"{k}={_fmt(v)}" for k, v in r.items() if k not in skip)
        print(
            f"{r['row'][:44]:44s} {_fmt(r.get('size')):>5s} {_fmt(r.get('sigma'), 1):>5s} {_fmt(r.get('ms')):>9s}  {notes}"
        )
    print()
    print(f"{'target':64s} {'value':>10s} {'limit':>10s}  pass")
    for t in targets:
        p = "n/a" if t["pass"] is None else ("PASS" if t["pass"] else "FAIL")
        print(f"{t['target'][:64]:64s} {_fmt(t['value']):>10s} {t['op']}{_fmt(t['limit']):>9s}  {p}")


def run(
    quick: bool = False, out: Path | str | None = RESULTS, only: list[str] | None = None, verbose: bool = True
) -> dict[str, Any]:
    """Run the registered rows (all, or ``only``) and return (and write) the results."""
    set_threads()
    cfg = _config(quick)
    rows: list[dict[str, Any]] = []
    errors: dict[str, str] = {}
    for name, fn in ROWS.items():
        if only is not None and name not in only:
            continue
        try:
            got = fn(cfg)
        except Exception:  # noqa: BLE001 - a broken row is reported in full, the rest still run
            tb = traceback.format_exc()
            print(f"[benchmarks] row group {name!r} failed:\n{tb}")
            errors[name] = tb
            got = [{"row": name, "size": None, "sigma": None, "ms": None, "status": "error"}]
        for r in got:
            r.setdefault("group", name)
        rows.extend(got)
    machine = machine_info()
    targets = _targets(rows, cfg) if only is None or "layers" in only else []
    result = {"machine": machine, "quick": quick, "config": cfg, "rows": rows, "targets": targets, "errors": errors}
    if verbose:
        _print(rows, targets, machine)
    if out is not None:
        Path(out).write_text(json.dumps(result, indent=2, default=str) + "\n", encoding="utf-8")
        if verbose:
            print(f"\nwrote {out}")
    return result


def run_gpu(quick: bool = False, out: Path | str | None = RESULTS_GPU, verbose: bool = True) -> dict[str, Any]:
    """``--device cuda``: every GPU measurement (benchmarks/bench_gpu.py); skips with the reason without CUDA."""
    from .bench_gpu import bench_gpu

    res = {"machine": machine_info(), "quick": quick, **bench_gpu(quick=quick)}
    if verbose:
        if res["status"] != "ok":
            print(f"[benchmarks] GPU: {res['status']}: {res['reason']}")
        for r in res["rows"]:
            print(f"{r['row'][:60]:60s} {_fmt(r.get('ms')):>9s}  {r.get('status', '')}")
    if out is not None:
        Path(out).write_text(json.dumps(res, indent=2, default=str) + "\n", encoding="utf-8")
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--device",
        choices=("cpu", "cuda"),
        default="cpu",
        help="cuda: only the GPU script (benchmarks/bench_gpu.py), written to results_gpu.json",
    )
    ap.add_argument("--quick", action="store_true", help="small sizes, few repeats (seconds; asserts nothing)")
    ap.add_argument("--out", default=str(RESULTS), help="JSON output path")
    ap.add_argument("--only", default=None, help=f"comma-separated row groups out of {sorted(ROWS)}")
    args = ap.parse_args(argv)
    if args.device == "cuda":
        run_gpu(args.quick)
        return 0
    run(args.quick, args.out, args.only.split(",") if args.only else None)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
