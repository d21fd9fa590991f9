"""The one place that creates OpenGL contexts and compiles shaders.

Contexts are headless: ``moderngl.create_standalone_context(backend="egl")``,
which needs no display. On a machine without a GPU driver, EGL runs on
Mesa's software rasterizer *llvmpipe*; :func:`context_info` reports which
renderer was picked (also logged at INFO level on the ``torch_arelief.render``
logger).

Shader sources are ``.glsl`` files shipped in ``torch_arelief/render/shaders``
and read through :mod:`importlib.resources`. :func:`build_program` injects
``#define`` lines after ``#version`` and restores the file's own line
numbers with ``#line``, so a compile error is reported as ``file:line``.
"""

from __future__ import annotations

import importlib.resources
import logging
import re
from collections.abc import Mapping
from typing import Any

from ..checks import require
from ..errors import GLContextError, ShaderError

__all__ = ["create_context", "make_current", "context_info", "load_shader", "build_program", "MIN_GL_VERSION"]

log = logging.getLogger("torch_arelief.render")

#: OpenGL 3.3 core: float colour attachments, multiple render targets, GLSL 330.
MIN_GL_VERSION = 330

_INSTALL_HINT = (
    "A headless EGL context needs an EGL driver: on a CPU-only Debian/Ubuntu machine install "
    "Mesa's (`apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri`, which gives the llvmpipe "
    "software renderer); on an NVIDIA machine install the NVIDIA driver (it ships libEGL_nvidia)."
)


def create_context(require_version: int = MIN_GL_VERSION) -> Any:
    """A new headless ``moderngl.Context`` (EGL backend, OpenGL >= ``require_version``).

    Raises:
        MissingDependencyError: moderngl (extra ``gl``) is not installed.
        GLContextError: no EGL context could be made; the message says what
            failed and what to install.
    """
    moderngl = require("moderngl", "gl", "The OpenGL rasterizer")
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=require_version)
    except Exception as exc:  # noqa: BLE001 - glcontext raises bare Exceptions/OSErrors
        raise GLContextError(
            f"could not create a headless OpenGL {require_version // 100}.{require_version % 100 // 10} "
            f"context through EGL ({type(exc).__name__}: {exc}). {_INSTALL_HINT}"
        ) from exc
    info = context_info(ctx)
    log.info("OpenGL context: GL_RENDERER=%s GL_VERSION=%s", info["GL_RENDERER"], info["GL_VERSION"])
    return ctx


def make_current(ctx: Any) -> None:
    """Make ``ctx`` the calling thread's current context, and leave it current.

    Several contexts can live in one process (one per rasterizer), and GL
    calls go to whichever is current. glcontext's ``with ctx:`` does not
    restore an outer context when blocks nest (the exit leaves *no* context
    current), so every entry point calls this instead and never exits.
    """
    ctx.__enter__()


def context_info(ctx: Any) -> dict[str, Any]:
    """``GL_RENDERER``, ``GL_VENDOR``, ``GL_VERSION`` and the limits the rasterizer uses."""
    info = ctx.info
    keys = (
        "GL_RENDERER",
        "GL_VENDOR",
        "GL_VERSION",
        "GL_MAX_DRAW_BUFFERS",
        "GL_MAX_COLOR_ATTACHMENTS",
        "GL_MAX_RENDERBUFFER_SIZE",
        "GL_MAX_VERTEX_ATTRIBS",
    )
    return {k: info.get(k) for k in keys}


def load_shader(name: str) -> str:
    """The text of the packaged shader ``name`` (for example ``"gbuffer.frag"``, the file
    ``gbuffer.frag.glsl``; the ``.glsl`` suffix is optional).

    Raises:
        ShaderError: no such file in ``torch_arelief/render/shaders``.
    """
    if not name.endswith(".glsl"):
        name = name + ".glsl"
    res = importlib.resources.files("torch_arelief.render").joinpath("shaders", name)
    try:
        return res.read_text(encoding="utf-8")
    except (FileNotFoundError, OSError) as exc:
        raise ShaderError(f"shader file {name!r} not found in torch_arelief/render/shaders ({exc})") from None


def _inject(source: str, defines: Mapping[str, Any]) -> str:
    if not defines:
        return source
    lines = source.split("\n")
    if not lines[0].lstrip().startswith("#version"):
        raise ShaderError("shader source must start with a #version line to take defines")
    extra = [f"#define {k} {v}" for k, v in defines.items()]
    return "\n".join([lines[0], *extra, "#line 2", *lines[1:]])


# Mesa: "0:12(5): error: ..."; NVIDIA: "0(12) : error C0000: ..."; others "ERROR: 0:12: ...".
_LINE_RE = re.compile(r"(?:^|\s)\d+[:(](\d+)[):(]")


def _shader_error(message: str, files: Mapping[str, tuple[str, str]]) -> ShaderError:
    """Turn moderngl's compiler log into ``file:line: message`` plus the offending line."""
    stage, (fname, source) = next(iter(files.items()))
    for key, value in files.items():
        if key in message:
            stage, (fname, source) = key, value
            break
    src_lines = source.split("\n")
    for raw in message.split("\n"):
        m = _LINE_RE.search(raw)
        if m and "error" in raw.lower():
            line = int(m.group(1))
            text = src_lines[line - 1].strip() if 0 < line <= len(src_lines) else ""
            return ShaderError(f"{fname}:{line}: {raw.strip()}\n    {text}")
    names = " + ".join(f for f, _ in files.values())
    return ShaderError(f"{names}: shader failed to compile or link:\n{message.strip()}")


def build_program(
    ctx: Any,
    vertex: str,
    fragment: str,
    defines: Mapping[str, Any] | None = None,
    *,
    sources: Mapping[str, str] | None = None,
) -> Any:
    """Compile and link the packaged shaders ``vertex`` + ``fragment`` into a program.

    Args:
        ctx: a ``moderngl.Context``.
        vertex, fragment: shader file names in ``torch_arelief/render/shaders``.
        defines: ``#define NAME value`` lines inserted after ``#version``.
        sources: optional ``{file name: source}`` overriding the packaged text
            (tests use it to check error reporting).

    Raises:
        ShaderError: compile or link failure, naming the file and line.
    """
    moderngl = require("moderngl", "gl", "The OpenGL rasterizer")
    sources = dict(sources or {})
    vs = sources.get(vertex) or load_shader(vertex)
    fs = sources.get(fragment) or load_shader(fragment)
    defines = dict(defines or {})
    make_current(ctx)
    try:
        return ctx.program(vertex_shader=_inject(vs, defines), fragment_shader=_inject(fs, defines))
    except moderngl.Error as exc:
        raise _shader_error(str(exc), {"vertex_shader": (vertex, vs), "fragment_shader": (fragment, fs)}) from None
