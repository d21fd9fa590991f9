"""The style registry: one entry per style, and everything else derives from it.

``STYLES`` maps a style's name to its :class:`StyleSpec`: the module class, its
default ARM, what it reads, its defaults, its ONNX builder, its studio shader and
whether :func:`~torch_arelief.train.fit_arm` supports it. The command line's
choices (``render``, ``animate``, ``batch``, ``export``, ``studio``), the pipeline
(:func:`torch_arelief.pipeline.build_shader`), the studio (server and page, through
its ``/api/config``), :func:`~torch_arelief.train.fit_arm` and
:func:`~torch_arelief.onnx.export_onnx` read this table.

**A new style** is one module in ``torch_arelief/styles/`` (a :class:`~torch_arelief.styles.base.StyleBase`
subclass with its functional form and, where it has one, its ONNX builder) and one
entry here, plus its studio shader in ``torch_arelief/styles/glsl/NAME.glsl``.

This module imports neither torch nor the style modules: the command line builds its
parsers from it cheaply, and :meth:`StyleSpec.module_class` imports a style on first use.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from .. import defaults
from ..errors import ParameterError

__all__ = ["StyleSpec", "STYLES", "style_spec", "style_names", "GLSL_DIR"]

#: The folder of the studio's per-style shaders (package data).
GLSL_DIR = Path(__file__).with_name("glsl")
#: The line that splices a shared shader piece of :data:`GLSL_DIR` into a style's shader.
GLSL_INCLUDE = "// #include "


#: Keywords whose ``None`` is a value, not "unset": ``background=None`` is RGBA output.
_NONE_IS_A_VALUE = frozenset({"background"})


def _resolve(path: str) -> Any:
    """``"package.module:attribute"`` -> the attribute (the style modules are imported on first use)."""
    module, _, attr = path.partition(":")
    return getattr(importlib.import_module(module), attr)


@dataclass(frozen=True)
class StyleSpec:
    """One style of the registry.

    Attributes:
        name: the style's name (``--style NAME``, ``build_shader(NAME)``, the studio's menu).
        summary: one line for ``--help`` and the docs.
        module: ``"package.module:Class"`` of its :class:`~torch_arelief.styles.base.StyleBase` subclass.
        arm: the ARM preset it uses unless told otherwise (``None``: it reads no ARM).
        reads: the G-buffer fields it needs beyond ``normal`` and ``mask`` (``"convexity"``,
            ``"smoothed_normals"``): what a renderer must provide.
        light: whether it reads a light.
        defaults: constructor keywords that make this entry (``descriptor`` is cel shading
            with the colour-code ARM).
        options: the further :func:`~torch_arelief.pipeline.build_shader` keywords it takes
            (``toon``, ``temperature``, ``contrast``, ...), by constructor name.
        onnx: ``"package.module:function"`` of its runtime-shaped ONNX builder, or ``None``
            (the export then traces the torch graph).
        glsl: its studio shader's file name in :data:`GLSL_DIR`, or ``None``.
        arm_channels: the ARM channel counts it reads (1: a relief value; 3, 4: a colour).
        fit: whether :func:`~torch_arelief.train.fit_arm` recovers an ARM from its pictures.
        outline: its default outline width in pixels (:mod:`~torch_arelief.styles.outline`; 0: none):
            on where the style alone would lose its silhouette on the default white background
            (measured: ``docs/guides/styles.md``); ``build(outline=...)`` and ``--outline`` override it.
        neighbours: whether a pixel's value reads its neighbours' relief values (``lines``: the
            gradient of ``r``; ``exaggerated``, ``xtoon``: ``r`` at the screen scale), so the studio
            page redraws whole frames after a stroke, not only the pixels whose own ``S`` lies under
            the brush.
        per_pixel: the constructor keywords of its per-pixel variant, where each pixel's value
            depends on its own ``r`` only: what ``fit_arm`` differentiates through and what the
            studio page redraws per stroke (counter-shading: the paper's formula, ``smoothing=0``).
    """

    name: str
    summary: str
    module: str
    arm: str | None
    reads: tuple[str, ...] = ()
    light: bool = True
    defaults: Mapping[str, Any] = field(default_factory=dict)
    options: tuple[str, ...] = ()
    onnx: str | None = None
    glsl: str | None = None
    arm_channels: tuple[int, ...] = (1,)
    fit: bool = False
    per_pixel: Mapping[str, Any] = field(default_factory=dict)
    outline: float = 0.0
    neighbours: bool = False

    def module_class(self) -> type:
        """The style's module class (imports its module on first use)."""
        return _resolve(self.module)  # type: ignore[no-any-return]

    def onnx_builder(self) -> Callable[..., str] | None:
        """Its ONNX graph builder, or ``None``."""
        return None if self.onnx is None else _resolve(self.onnx)

    def glsl_source(self) -> str | None:
        """Its studio shader's source text, or ``None``; each ``// #include NAME.glsl`` line is
        replaced by that shared file of :data:`GLSL_DIR` (one level: a shared piece includes nothing)."""
        if self.glsl is None:
            return None
        lines = []
        for line in (GLSL_DIR / self.glsl).read_text(encoding="utf-8").splitlines(keepends=True):
            if line.startswith(GLSL_INCLUDE):
                line = (GLSL_DIR / line[len(GLSL_INCLUDE) :].strip()).read_text(encoding="utf-8")
            lines.append(line)
        return "".join(lines)

    def keywords(self) -> tuple[str, ...]:
        """The :func:`~torch_arelief.pipeline.build_shader` keywords it reads."""
        common = ("background", "convexity", "outline", "outline_colour")
        if self.arm is not None:
            common += ("arm", "sigma", "scale")
        if self.light:
            common += ("light",)
        return common + self.options

    def build(self, **kwargs: Any) -> Any:
        """Its module with :attr:`defaults` and the given keywords (``None`` values keep the
        module's defaults, but ``background=None``, which asks for RGBA output).

        Raises:
            ParameterError: a keyword this style does not read.
        """
        allowed = set(self.keywords())
        unknown = sorted(k for k, v in kwargs.items() if v is not None and k not in allowed)
        if unknown:
            raise ParameterError(
                f"{self.name}: does not read {', '.join(unknown)} (it reads {', '.join(sorted(allowed))})"
            )
        kw = {**self.defaults, **{k: v for k, v in kwargs.items() if v is not None or k in _NONE_IS_A_VALUE}}
        if self.arm is not None and kw.get("arm") is None:
            kw["arm"] = self.arm
        if kw.get("outline") is None and self.outline > 0:
            kw["outline"] = self.outline
        return self.module_class()(**kw)


def _entry(spec: StyleSpec) -> tuple[str, StyleSpec]:
    return spec.name, spec


#: Every style, by name, in menu order.
STYLES: Mapping[str, StyleSpec] = MappingProxyType(
    dict(
        [
            _entry(
                StyleSpec(
                    "cel",
                    "cel shading: the relief value is the pixel (Fig. 1c/1d)",
                    "torch_arelief.styles.cel:CelShading",
                    arm="convexity",
                    reads=("convexity",),
                    light=False,
                    onnx="torch_arelief.styles.cel:cel_onnx",
                    glsl="cel.glsl",
                    arm_channels=(1, 3, 4),
                    fit=True,
                )
            ),
            _entry(
                StyleSpec(
                    "descriptor",
                    "the descriptor S as colour: cel shading through the colour-code ARM (Fig. 1b)",
                    "torch_arelief.styles.cel:CelShading",
                    arm="colorcode",
                    reads=("convexity",),
                    light=False,
                    onnx="torch_arelief.styles.cel:cel_onnx",
                    glsl="cel.glsl",
                    arm_channels=(3, 4),
                    outline=defaults.OUTLINE_WIDTH,
                )
            ),
            _entry(
                StyleSpec(
                    "lambert",
                    "plain diffuse shading, the reference the stylised shadings are compared with",
                    "torch_arelief.styles.lambert:LambertShading",
                    arm=None,
                    options=("ambient", "albedo"),
                    arm_channels=(),
                    onnx="torch_arelief.styles.lambert:lambert_onnx",
                    glsl="lambert.glsl",
                    outline=defaults.OUTLINE_WIDTH,
                )
            ),
            _entry(
                StyleSpec(
                    "xtoon",
                    "X-Toon: a toon texture indexed by tone and detail = the relief value",
                    "torch_arelief.styles.xtoon:XToonShading",
                    arm="relief",
                    reads=("convexity",),
                    options=("toon", "tone", "smooth_relief"),
                    onnx="torch_arelief.styles.xtoon:xtoon_onnx",
                    glsl="xtoon.glsl",
                    fit=True,
                    outline=defaults.OUTLINE_WIDTH,
                    neighbours=True,
                )
            ),
            _entry(
                StyleSpec(
                    "counter",
                    "counter-shading: the relief value swaps light and shadow (Fig. 2b)",
                    "torch_arelief.styles.counter:CounterShading",
                    arm="relief",
                    reads=("convexity",),
                    options=("temperature", "colors", "smoothing"),
                    onnx="torch_arelief.styles.counter:counter_onnx",
                    glsl="counter.glsl",
                    fit=True,
                    per_pixel={"smoothing": 0.0},
                    outline=defaults.OUTLINE_WIDTH,
                )
            ),
            _entry(
                StyleSpec(
                    "exaggerated",
                    "ARM-controlled exaggerated shading over smoothed normals (Fig. 2c)",
                    "torch_arelief.styles.exaggerated:ExaggeratedShading",
                    arm="relief",
                    reads=("convexity", "smoothed_normals"),
                    options=("contrast", "num_scales", "source", "lam", "ambient", "smooth_relief"),
                    onnx="torch_arelief.styles.exaggerated:exaggerated_onnx",
                    glsl="exaggerated.glsl",
                    outline=defaults.OUTLINE_WIDTH,
                    neighbours=True,
                )
            ),
            _entry(
                StyleSpec(
                    "lines",
                    "line drawing: the outline plus lines where the relief value crosses levels (paint the ARM "
                    "to choose them)",
                    "torch_arelief.styles.lines:LineShading",
                    arm="cylinders",
                    reads=("convexity",),
                    light=False,
                    defaults={"levels": defaults.LINE_LEVELS, "line_width": defaults.LINE_WIDTH},
                    options=("levels", "line_width"),
                    onnx="torch_arelief.styles.lines:lines_onnx",
                    glsl="lines.glsl",
                    outline=defaults.OUTLINE_WIDTH,
                    neighbours=True,
                )
            ),
        ]
    )
)


def style_names(*, fit: bool = False) -> tuple[str, ...]:
    """The registry's names in menu order (``fit=True``: those :func:`~torch_arelief.train.fit_arm` supports)."""
    return tuple(n for n, s in STYLES.items() if s.fit or not fit)


def style_spec(name: Any, what: str = "style") -> StyleSpec:
    """The entry of ``name``, or :class:`~torch_arelief.errors.ParameterError` naming the styles."""
    spec = STYLES.get(name) if isinstance(name, str) else None
    if spec is None:
        raise ParameterError(f"{what}: expected one of {', '.join(STYLES)}, got {name!r}")
    return spec
