"""Run exported models against stored torch outputs with onnxruntime and numpy only.

    python export/check_models.py DIR [--threads N]

``DIR`` holds pairs ``NAME.onnx`` + ``NAME.npz``; the ``.npz`` has the graph
inputs under their names, the torch output as ``expected`` and the tolerance
as ``atol`` (and, for thresholded styles, ``max_fraction``: the share of
pixels allowed to differ by more than ``atol``). Every model runs at
``ORT_ENABLE_EXTENDED`` and at ``ORT_ENABLE_ALL`` (NCHWc kernels: the default
of ``OnnxShader``). Prints one JSON line per model and level and exits 1 if any model fails to load, to run or to match. It imports
nothing of torch_arelief, so it runs in a bare environment holding an old
onnxruntime (``make ort-min``), which is how the compatibility floor in
export/README.md is tested.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def check(directory: Path, threads: int = 1) -> list[dict]:
    import numpy as np
    import onnxruntime as ort

    results = []
    levels = {
        "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
        "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
    }
    for model, level in ((m, lv) for m in sorted(directory.glob("*.onnx")) for lv in levels):
        data = np.load(model.with_suffix(".npz"))
        row = {"model": model.name, "level": level, "onnxruntime": ort.__version__}
        try:
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = threads
            opts.graph_optimization_level = levels[level]
            sess = ort.InferenceSession(str(model), opts, providers=["CPUExecutionProvider"])
            feed = {i.name: data[i.name] for i in sess.get_inputs()}
            out = sess.run(None, feed)[0]
            expected = data["expected"]
            diff = np.abs(out.astype(np.float64) - expected) if out.shape == expected.shape else None
            atol = float(data["atol"])
            frac = float(data["max_fraction"]) if "max_fraction" in data else 0.0
            row["max_abs_diff"] = None if diff is None else float(diff.max())
            row["ok"] = diff is not None and float((diff > atol).mean()) <= frac
        except Exception as exc:  # noqa: BLE001 - reported per model, the others still run
            row["ok"] = False
            row["error"] = f"{type(exc).__name__}: {exc}"
        results.append(row)
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("directory", type=Path)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    results = check(args.directory, args.threads)
    for r in results:
        print(json.dumps(r))
    if not results:
        print(json.dumps({"error": f"no .onnx models in {args.directory}"}))
        return 1
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
