"""Write the docs' performance page from the benchmark results, so that no figure is typed by hand.

    python -m benchmarks.docs_page docs/guides/performance.md           # rewrite it (make docs-performance)
    python -m benchmarks.docs_page --check docs/guides/performance.md   # fail when it is stale (make docs)

``results.json`` (``make bench``) is rendered by :func:`benchmarks.report.render`, the tables the
README carried; every other ``benchmarks/*.json`` gets its machine, its date, its targets and its
measured values, flattened from the JSON as they are.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from benchmarks import report

HERE = Path(__file__).resolve().parent

#: What each result file measures and the command that writes it (files not listed get their name).
ABOUT: dict[str, tuple[str, str]] = {
    "results.json": ("The layers: curvedness, descriptor, cel, onnxruntime, G-buffer pass", "make bench"),
    "results_batch.json": ("Batch rendering, process pool and Ray", "python benchmarks/bench_batch.py"),
    "results_gpu.json": ("GPU rows", "make bench-gpu"),
    "dynamic_results.json": (
        "Dynamic scenes: per-frame curvature, end to end, temporal coherence",
        "python -m benchmarks.bench_dynamic",
    ),
    "functional_curvature.json": (
        "principal_curvatures(V, F) on a 100k-vertex torus",
        "python -m benchmarks.bench_functional_curvature",
    ),
    "image_agreement.json": (
        "Image-space D against the mesh path's D on the shared meshes",
        "python -m benchmarks.bench_image --agreement",
    ),
    "image_quadric_speed.json": (
        "Image-space quadric fit against the derivative method",
        "python -m benchmarks.bench_image --skip-speed --quadric-speed",
    ),
    "compare_results.json": ("Before/after ratios of the hot paths", "make bench-compare BASE=<rev>"),
    # the files other branches of this wave add (#25, #29): named here so that they land with a title
    "blender_results.json": ("Blender's passes through the mesh-free path", "make test-blender"),
    "image_restated.json": (
        "The restated image-D criterion on the shared meshes",
        "python -m benchmarks.bench_image --restated",
    ),
    "look_results.json": ("The look: seams, speckle, low-poly (issue #25)", "python -m benchmarks.bench_look"),
    "look_cost_results.json": ("The look: supersampling, outline, lines", "python -m benchmarks.bench_look_cost"),
    "look_silhouettes.json": (
        "The look at the defaults on procedural meshes: silhouettes, interior lines (issue #25)",
        "python examples/look.py --json benchmarks/look_silhouettes.json",
    ),
    "look_silhouettes_no_outline.json": (
        "The same without outlines",
        "python examples/look.py --outline 0 --json benchmarks/look_silhouettes_no_outline.json",
    ),
    "look_random.json": (
        "The look at the defaults on nine shapes drawn at random by a seed (issue #25)",
        "python examples/look.py --meshes random:0,...,random:8 --json benchmarks/look_random.json",
    ),
    "look_lines_scans.json": (
        "The lines style on the shared scans: interior lines (issue #25)",
        "python examples/look.py --styles lines --meshes ../shared/meshes/bunny.obj,... "
        "--json benchmarks/look_lines_scans.json",
    ),
    "speckle_results.json": (
        "The look: where speckle and low-poly facets come from (candidate fixes)",
        "python -m benchmarks.bench_speckle",
    ),
}
#: Flattened values shown per file, at most (the JSON holds the rest).
MAX_VALUES = 60
#: Rows shown per table, at most.
MAX_ROWS = 40
HEADER = (
    "# Performance\n\n"
    "<!-- Written by `python -m benchmarks.docs_page` from benchmarks/*.json: do not edit by hand. -->\n\n"
    "Every figure on this page is read from a result file in `benchmarks/` (one section per file, "
    "with the machine and date of its run). These are 2-core shared machines: read ratios within one "
    "run, not absolute times across runs. How the runs were made and how to read them: "
    "[the performance notes of 2026-12-16](../notes/2026-12-16-performance.md). "
    "`make docs-performance` rewrites this page after a benchmark run.\n"
)


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def _machine(data: dict[str, Any]) -> str | None:
    m = data.get("machine")
    if not isinstance(m, dict):
        ms = data.get("machines")
        m = next(iter(ms.values()), None) if isinstance(ms, dict) and ms else None
    if not isinstance(m, dict):
        return None
    load = m.get("load_avg_1min")
    parts = [
        f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores",
        f"torch {m.get('torch', '?')}",
        f"date {str(m.get('date', data.get('date', '?')))[:16].replace('T', ' ')}",
    ]
    if isinstance(load, (int, float)):
        parts.append(f"1-minute load {load:.2f}")
    return "; ".join(parts)


def _targets(data: Any, found: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every ``{target, value, op, limit, pass}`` row anywhere in the JSON, in document order."""
    if isinstance(data, dict):
        for k, v in data.items():
            if k == "targets" and isinstance(v, list):
                found += [t for t in v if isinstance(t, dict) and "target" in t]
            else:
                _targets(v, found)
    elif isinstance(data, list):
        for v in data:
            _targets(v, found)
    return found


def _leaves(data: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Scalar values of nested objects as ``a / b / c`` paths (lists and targets left out)."""
    out: list[tuple[str, Any]] = []
    if isinstance(data, dict):
        for k, v in data.items():
            if k in ("machine", "machines", "targets", "config"):
                continue
            out += _leaves(v, f"{prefix} / {k}" if prefix else str(k))
    elif not isinstance(data, list):
        out.append((prefix, data))
    return out


def _current_onnx(result: Any) -> bool:
    rows = result.get("rows") if isinstance(result, dict) else None
    return bool(rows) and all("threads" in r for r in rows)


def _table(rows: list[Any]) -> list[str]:
    """A list of flat objects as one Markdown table (columns: the union of their keys, in order)."""
    rows = [r for r in rows if isinstance(r, dict)]
    if not rows:
        return []
    cols: list[str] = []
    for r in rows:
        cols += [k for k, v in r.items() if k not in cols and k != "group" and not isinstance(v, (dict, list))]
    cols = [c for c in cols if any(r.get(c) is not None for r in rows)]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |" for r in rows[:MAX_ROWS]]
    if len(rows) > MAX_ROWS:
        out += ["", f"({len(rows) - MAX_ROWS} more rows in the file.)"]
    return out


def _row_lists(data: Any, prefix: str = "") -> list[tuple[str, list[Any]]]:
    """Every list of objects in the JSON (their path, the list), targets left out."""
    out: list[tuple[str, list[Any]]] = []
    if isinstance(data, dict):
        for k, v in data.items():
            if k in ("targets", "machine", "machines"):
                continue
            path = f"{prefix} / {k}" if prefix else str(k)
            out += _row_lists(v, path)
    elif isinstance(data, list) and data and all(isinstance(x, dict) for x in data):
        out.append((prefix or "rows", data))
        for i, x in enumerate(data):
            out += [
                (f"{p} (entry {i})" if not prefix else p, rows)
                for p, rows in _row_lists({k: v for k, v in x.items() if isinstance(v, (list, dict))}, prefix)
            ]
    return out


def section(name: str, data: Any) -> str:
    """The Markdown section of one result file."""
    title, command = ABOUT.get(name, (name, "see the file"))
    lines = [f"## {title}", "", f"`benchmarks/{name}`, written by `{command}`."]
    if isinstance(data, dict):
        machine = _machine(data)
        if machine:
            lines += ["", f"Machine: {machine}."]
    if name == "results.json" and isinstance(data, dict) and "rows" in data:
        # report.py renders the onnxruntime rows of bench_onnx's current schema; this file holds an
        # older run of it, shown as the table it is
        old = [r for r in data["rows"] if r.get("row") == "bench_onnx" and not _current_onnx(r.get("result"))]
        kept = {**data, "rows": [r for r in data["rows"] if not any(r is o for o in old)]}
        lines += ["", report.render(kept).rstrip(), ""]
        for r in old:
            lines += ["### onnxruntime against torch (the run's own schema)", ""]
            lines += _table(r["result"].get("rows", [])) + [""]
        return "\n".join(lines)
    targets = _targets(data, [])
    if targets:
        lines += ["", "| target | value | limit | holds |", "|---|---|---|---|"]
        for t in targets:
            limit = f"{t.get('op', '')} {_fmt(t.get('limit'))}".strip()
            lines.append(f"| {_fmt(t['target'])} | {_fmt(t.get('value'))} | {limit} | {_fmt(t.get('pass'))} |")
    for path, rows in _row_lists(data):
        groups: dict[str, list[Any]] = {}
        for r in rows:  # rows of several kinds share a list, told apart by their "group"
            groups.setdefault(str(r.get("group", "")), []).append(r)
        for group, members in groups.items():
            table = _table(members)
            if table:
                lines += ["", f"`{path}`" + (f", group `{group}`" if group else "") + ":", ""] + table
    leaves = _leaves(data)
    if leaves:
        shown = leaves[:MAX_VALUES]
        lines += ["", "| measured | value |", "|---|---|"]
        lines += [f"| {_fmt(k)} | {_fmt(v)} |" for k, v in shown]
        if len(leaves) > len(shown):
            lines += ["", f"({len(leaves) - len(shown)} more values in the file.)"]
    lines.append("")
    return "\n".join(lines)


def page(folder: Path = HERE) -> str:
    """The whole page: results.json first, then the other result files by name."""
    files = sorted(folder.glob("*.json"), key=lambda p: (p.name != "results.json", p.name))
    parts = [HEADER]
    for path in files:
        parts.append(section(path.name, json.loads(path.read_text(encoding="utf-8"))))
    return "\n".join(parts).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", type=Path, help="the page to write (or check)")
    p.add_argument("--check", action="store_true", help="exit 1 when the page differs from the results")
    p.add_argument("--results", type=Path, default=HERE, help="folder of the result files (default: benchmarks/)")
    a = p.parse_args(argv)
    text = page(a.results)
    if a.check:
        if not a.out.is_file() or a.out.read_text(encoding="utf-8") != text:
            print(
                f"{a.out} is stale: run `make docs-performance` (python -m benchmarks.docs_page {a.out})",
                file=sys.stderr,
            )
            return 1
        return 0
    a.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = a.out.with_name(f".{a.out.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
