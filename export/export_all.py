"""Export every shading style to ONNX, one self-contained ``.onnx`` file per style.

    python export/export_all.py -o export/out            # ARM and light baked in
    python export/export_all.py -o export/out --arm-input --light-input

Equivalent to ``arelief export -o DIR``. See export/README.md for the graphs'
inputs, outputs and conventions.
"""

from __future__ import annotations

import argparse
import sys

from torch_arelief.cli import main as arelief


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", default="export/out")
    p.add_argument("--opset", type=int, default=18)
    p.add_argument("--arm-input", action="store_true")
    p.add_argument("--light-input", action="store_true")
    p.add_argument("--styles", default=None, help="comma-separated subset")
    a = p.parse_args(argv)
    args = ["export", "-o", a.output, "--opset", str(a.opset)]
    args += ["--arm-input"] * a.arm_input + ["--light-input"] * a.light_input
    args += ["--styles", a.styles] if a.styles else []
    return arelief(args)


if __name__ == "__main__":
    sys.exit(main())
