"""``arelief studio --export DIR``: the painting studio as a folder any static file server can host.

The folder holds the page (``index.html`` and ``static/``, the same files the server sends), the
mesh with its curvature and smoothed normals baked in (``data/mesh_B.bin``, :func:`.views.pack_mesh`),
the starting ARM, every ARM preset and toon texture the page may ask for, and the page's
configuration (``data/config.json``, what ``/api/config`` answers); with ``blend``, the mesh file is a
blend-shape sequence's payload (:func:`.blend.pack_blend`) and the page plays it. The page computes every view
itself (G-buffer, curvedness, S, lookup, style), so painting, orbiting, zooming, relighting and
changing sigma or ``L0`` need no Python: ``python -m http.server -d DIR`` serves it. What needs
the library (saving an ARM PNG through ``ARM.save``, ONNX export, another mesh, another number of
smoothing scales) is switched off in the exported page. Every file is written atomically.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from ..arm import ARM, PRESETS
from ..atomic import atomic_write
from ..errors import ParameterError
from ..geometry.smoothing import DEFAULT_NUM_SCALES
from ..pipeline import DEFAULT_ARMS, load_arm
from ..styles.xtoon import TOON_PRESETS, toon_texture
from .blend import DEFAULT_STEPS, BlendSequence
from .views import STUDIO_STYLES, MeshLibrary, encode_texture, pack_mesh, page_config

__all__ = ["export_studio", "PRESET_SIZE", "EXPORT_MARKER"]

STATIC_DIR = Path(__file__).resolve().parent / "static"
#: The side of the ARM presets the page loads (its ``loadPreset`` default).
PRESET_SIZE = 256
#: The line the exported ``index.html`` carries in its head: the page then reads ``data/`` files.
EXPORT_MARKER = "<script>window.ARELIEF_EXPORT = true;</script>"


def _write(path: Path, data: bytes) -> None:
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)


def export_studio(
    folder: str | Path,
    mesh: str | Path | None = None,
    *,
    arm: str | None = None,
    style: str = "cel",
    size: tuple[int, int] = (512, 512),
    blend: Any = None,
    blend_steps: int | None = None,
) -> Path:
    """Write the self-contained studio for ``mesh`` (``None``: the built-in scene) into ``folder``.

    Args:
        folder: the output folder (created; files already there are replaced).
        mesh: a mesh file, or ``None``.
        arm: the starting ARM (a preset name or a PNG path), or ``None`` for the style's default.
        style: the starting style (one of the studio's styles).
        size: ``(H, W)`` of the view.
        blend: keyframe mesh files of a blend-shape sequence (``arelief studio --blend``): the page
            opens and plays it instead of ``mesh`` (its payload, :func:`.blend.pack_blend`, is the
            mesh file the exported page reads).
        blend_steps: sampled frames per keyframe segment of ``blend``.

    Returns:
        The folder.

    Raises:
        ParameterError: an unknown style, a folder path that is a file, a bad mesh or ARM.
    """
    if style not in STUDIO_STYLES:
        raise ParameterError(f"style: expected one of {', '.join(STUDIO_STYLES)}, got {style!r}")
    out = Path(folder)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--export: {out} exists and is not a folder")
    library = MeshLibrary(mesh)
    sequence = None
    if blend is not None:
        sequence = BlendSequence(blend, DEFAULT_STEPS if blend_steps is None else blend_steps)
    name = library.default if sequence is None else sequence.name
    mesh_obj = library.load(library.default) if sequence is None else None
    start_arm = load_arm(arm, DEFAULT_ARMS.get(style, "convexity"))
    assert start_arm is not None  # a default is given
    out.mkdir(parents=True, exist_ok=True)
    # the page and its modules, shaders and style sheet, as the server sends them
    shutil.copytree(STATIC_DIR, out / "static", dirs_exist_ok=True, ignore=shutil.ignore_patterns("index.html"))
    page = (STATIC_DIR / "index.html").read_text(encoding="utf-8")
    page = page.replace('<script type="module"', f'{EXPORT_MARKER}\n<script type="module"', 1)
    _write(out / "index.html", page.encode("utf-8"))
    data = out / "data"
    config: dict[str, Any] = page_config([name], name, style, size, arm, exported=True)
    _write(data / "config.json", json.dumps(config, indent=1).encode("utf-8"))
    packed = pack_mesh(mesh_obj, name, DEFAULT_NUM_SCALES) if sequence is None else sequence.pack(DEFAULT_NUM_SCALES)
    _write(data / f"mesh_{DEFAULT_NUM_SCALES}.bin", packed)
    _write(data / "arm_initial.bin", encode_texture(start_arm.texture, name=str(arm or "")))
    for preset in PRESETS:
        _write(
            data / f"arm_{preset}_{PRESET_SIZE}.bin",
            encode_texture(ARM.preset(preset, size=PRESET_SIZE).texture, name=preset),
        )
    for toon in TOON_PRESETS:
        _write(data / f"toon_{toon}.bin", encode_texture(toon_texture(toon), name=toon))
    return out
