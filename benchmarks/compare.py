"""Before/after timings of one change, from one run: ``python -m benchmarks.compare --base REV``.

Checks ``REV`` out into a temporary git worktree and times the same layers in the base and in
this working tree, alternating between the two trees (one subprocess per tree and round, each
importing its own ``torch_arelief``), so that both sides see the same machine load. Prints
the medians and the ratios (this tree / base: below 1 is faster) and appends them, dated,
to ``benchmarks/compare_results.json``.

Rows: the cel layer at 1024² (the fused CPU path, inference), the same layer through its
ONNX graph in onnxruntime, and the descriptor ``S`` alone. Timings are never asserted in
tests; this is how a change shows it did not slow the hot paths.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "compare_results.json"

# What one subprocess times: run with PYTHONPATH at the tree under test; prints one JSON line.
_PROBE = r"""
import json, sys, tempfile, time
from pathlib import Path
import torch
from torch_arelief import CelShading, ApparentRelief
size, repeats = int(sys.argv[1]), int(sys.argv[2])
torch.manual_seed(0)
y, x = torch.meshgrid(torch.linspace(-1, 1, size), torch.linspace(-1, 1, size), indexing="ij")
r2 = x * x + y * y
m = (r2 < 0.8).float()[None, None]
bump = 0.15 * torch.sin(9 * x) * torch.sin(7 * y)
n = torch.stack([x + bump, -y, torch.sqrt((1 - r2).clamp_min(0.05))])[None]
n = n / n.norm(dim=1, keepdim=True) * m
d = torch.stack([torch.cos(3 * x), torch.sin(3 * y)])[None]
d = d / d.norm(dim=1, keepdim=True).clamp_min(1e-6) * m
cel, rel = CelShading().eval(), ApparentRelief().eval()

def med(fn):
    for _ in range(2):
        fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter(); fn(); ts.append(1e3 * (time.perf_counter() - t0))
    ts.sort()
    return ts[len(ts) // 2]

out = {}
with torch.no_grad():
    out["cel fused (torch)"] = med(lambda: cel(n, d, m))
    out["descriptor S (torch)"] = med(lambda: rel(n, d, m))
try:
    from torch_arelief.onnx import OnnxShader, export_onnx
    with tempfile.TemporaryDirectory() as tmp:
        shader = OnnxShader(export_onnx(cel, Path(tmp) / "cel.onnx"))
        feed = {"normal": n.numpy(), "convexity": d.numpy(), "mask": m.numpy()}
        out["cel (onnxruntime)"] = med(lambda: shader(**feed))
except ImportError:
    pass
print(json.dumps(out))
"""


def _probe(tree: Path, size: int, repeats: int) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    res = subprocess.run(
        [sys.executable, "-c", _PROBE, str(size), str(repeats)],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    if res.returncode != 0:
        raise SystemExit(f"probe in {tree} failed:\n{res.stderr[-4000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.compare", description=__doc__.split("\n\n")[0])
    p.add_argument("--base", required=True, help="the git revision to compare against (e.g. a commit before a change)")
    p.add_argument("--size", type=int, default=1024, help="image side in pixels (default: %(default)s)")
    p.add_argument("--rounds", type=int, default=3, help="alternating rounds per tree (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=9, help="timed calls per round (default: %(default)s)")
    p.add_argument("--no-save", action="store_true", help=f"do not append to {RESULTS.name}")
    args = p.parse_args(argv)
    base_rev = subprocess.run(
        ["git", "rev-parse", "--short", args.base], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    head_rev = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(base), base_rev], cwd=ROOT, check=True)
        try:
            runs: dict[str, list[dict[str, float]]] = {"base": [], "head": []}
            for r in range(args.rounds):
                for side, tree in (("base", base), ("head", ROOT)) if r % 2 == 0 else (("head", ROOT), ("base", base)):
                    runs[side].append(_probe(tree, args.size, args.repeats))
                    print(f"round {r + 1}/{args.rounds} {side}: {runs[side][-1]}", file=sys.stderr)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=ROOT, check=False)
    rows = []
    for name in runs["head"][0]:
        b = statistics.median(x[name] for x in runs["base"] if name in x)
        h = statistics.median(x[name] for x in runs["head"])
        rows.append(
            {"row": name, "size": args.size, "base_ms": round(b, 3), "head_ms": round(h, 3), "ratio": round(h / b, 3)}
        )
    print(f"{'row':<24} {'base ms':>9} {'this ms':>9} {'ratio':>7}   (base {base_rev}, this tree {head_rev}+)")
    for row in rows:
        print(f"{row['row']:<24} {row['base_ms']:>9.2f} {row['head_ms']:>9.2f} {row['ratio']:>7.3f}")
    if not args.no_save:
        history = json.loads(RESULTS.read_text()) if RESULTS.is_file() else []
        history.append(
            {
                "date": dt.date.today().isoformat(),
                "base": base_rev,
                "head": head_rev,
                "rounds": args.rounds,
                "repeats": args.repeats,
                "threads": os.cpu_count(),
                "rows": rows,
            }
        )
        RESULTS.write_text(json.dumps(history, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
