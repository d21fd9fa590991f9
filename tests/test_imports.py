"""The package's import structure (issue 24, item 7).

No import cycle among the package's modules, counting function-local imports; function-local
imports of the package's own modules only where the target pulls in an optional heavy
dependency (numba kernels); and the image-space core imports and runs without OpenGL,
numba, a browser or Ray.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "torch_arelief"

#: Own modules that may be imported inside a function: each imports an optional heavy
#: dependency at its top (numba's JIT kernels), which ``import torch_arelief`` must not pay for.
LAZY_OK = {"torch_arelief._kernels", "torch_arelief.geometry._fast_curvature", "torch_arelief.image._quadric_fast"}


def _modules() -> dict[str, Path]:
    mods = {}
    for f in PACKAGE.rglob("*.py"):
        parts = f.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = f
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]) -> list[tuple[str, int, bool]]:
    """``(target module, line, at module level)`` for every import of an own module."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    top_level = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in mods]
            targets = subs or ([mod] if mod in mods else [])
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names if a.name in mods]
        else:
            continue
        out += [(t, node.lineno, id(node) in top_level) for t in targets]
    return out


def test_no_import_cycle_counting_function_local_imports() -> None:
    mods = _modules()
    graph = {n: {t for t, _, _ in _imports(n, p, mods) if t != n} for n, p in mods.items()}
    # a package imports its parents implicitly; an edge to a parent package is its __init__
    colour: dict[str, int] = {}
    stack: list[str] = []

    def visit(v: str) -> None:
        colour[v] = 1
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if colour.get(w) == 1:
                cycle = stack[stack.index(w) :] + [w]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if w not in colour:
                visit(w)
        stack.pop()
        colour[v] = 2

    for v in sorted(graph):
        if v not in colour:
            visit(v)


def test_function_local_imports_only_for_optional_heavy_dependencies() -> None:
    mods = _modules()
    bad = [
        f"{mods[n].relative_to(ROOT)}:{line} imports {t}"
        for n in mods
        for t, line, top in _imports(n, mods[n], mods)
        if not top and t not in LAZY_OK
    ]
    assert not bad, "function-local imports of the package's own modules:\n" + "\n".join(bad)


def test_image_space_core_without_gl_numba_browser_or_ray() -> None:
    code = (
        "import sys\n"
        "for m in ('moderngl', 'glcontext', 'numba', 'playwright', 'ray', 'onnxruntime', 'starlette'):\n"
        "    sys.modules[m] = None  # importing them raises ImportError\n"
        "import torch\n"
        "from torch_arelief import ARM, CelShading, GBuffer, curvedness\n"
        "from torch_arelief.styles import STYLES\n"
        "n = torch.zeros(1, 3, 16, 16); n[:, 2] = 1\n"
        "g = GBuffer.from_tensors(n, torch.full((1, 2, 16, 16), 0.7), torch.ones(1, 1, 16, 16))\n"
        "for name, spec in STYLES.items():\n"
        "    kw = {'source': 'image'} if 'smoothed_normals' in spec.reads else {}\n"
        "    assert spec.build(**kw)(g).shape[0] == 1, name\n"
        "print('ok')\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert res.returncode == 0 and res.stdout.strip().endswith("ok"), res.stderr[-3000:]
