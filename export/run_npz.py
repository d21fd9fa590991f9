"""Shade a saved G-buffer with an exported ONNX model, with onnxruntime only (no torch graph, no GL).

    arelief gbuffer bunny.obj -o bunny.npz          # on a machine with OpenGL
    arelief export -o models                        # anywhere
    python export/run_npz.py models/cel.onnx bunny.npz -o bunny-cel.png

Inputs the model lists are taken from the .npz by name (``normal``,
``convexity``, ``mask``, ``extra_smoothed_normals`` for ``smoothed_normals``);
``--arm FILE.png`` feeds a painted ARM to a model exported with ``--arm-input``;
``--light AZ,EL`` feeds the light of a model exported with ``--light-input``.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model")
    p.add_argument("gbuffer")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--arm", default=None, help="ARM PNG for models exported with --arm-input")
    p.add_argument("--light", default="30,45", help="AZ,EL degrees for models exported with --light-input")
    a = p.parse_args(argv)

    from torch_arelief.imageio import load_image, save_image
    from torch_arelief.onnx import OnnxShader

    shader = OnnxShader(a.model, output="numpy")
    data = np.load(a.gbuffer)
    feed = {}
    for name in shader.inputs:
        if name == "arm":
            if a.arm is None:
                p.error(f"{a.model} takes an ARM input: pass --arm FILE.png")
            feed[name] = load_image(a.arm).numpy()
        elif name == "light":
            az, el = (math.radians(float(v)) for v in a.light.split(","))
            feed[name] = np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)], np.float32)
        else:
            key = name if name in data else f"extra_{name}"
            if key not in data:
                p.error(f"{a.gbuffer} has no array {name!r} (has {sorted(data.files)})")
            feed[name] = data[key].astype(np.float32)
    image = shader(**feed)
    import torch

    print(save_image(torch.from_numpy(image[:1]), a.output).resolve())
    return 0


if __name__ == "__main__":
    sys.exit(main())
