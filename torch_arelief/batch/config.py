"""What a batch renders (:class:`BatchConfig`): validated once, before any work, and shipped to workers."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import defaults
from ..checks import check_samples
from ..errors import ParameterError
from ..geometry.smoothing import DEFAULT_NUM_SCALES
from ..pipeline import DEFAULT_ARMS, SHADING_STYLES, load_arm
from ..render.rasterizer import _check_size
from ..styles.outline import check_outline_width
from ..styles.registry import STYLES
from .views import ViewSampler, ViewSpec, specs_to_json

__all__ = ["BatchConfig", "DEFAULT_STYLES", "MAX_VIEWS"]

DEFAULT_STYLES = ("cel", "descriptor", "xtoon")
#: Most views (or cameras) per mesh: each is an image per style in memory while the mesh is encoded.
MAX_VIEWS = 1024


@dataclass(frozen=True)
class BatchConfig:
    """Settings of a batch run (everything that decides the pictures, plus how workers run).

    Attributes:
        styles: shading styles, each one PNG per view (see ``pipeline.SHADING_STYLES``).
        size: ``(H, W)`` of every image.
        views: number of views drawn per mesh from ``seed`` (ignored with ``cameras``).
        seed: seed of the drawn views.
        cameras: explicit views (a camera file), the same for every mesh.
        sampler: the ranges the views are drawn from.
        gbuffers: also write each view's G-buffer ``.npz`` (as ``arelief gbuffer``).
        sigma: curvedness scale in pixels (default: the styles' default).
        scale: curvedness normalisation ``L0``; ``None`` fits it per view as
            ``arelief render`` does for a mesh (twice the median curvedness).
        arms: ``{style: preset name or PNG path}``; unset styles take their default ARM.
        background: grey level, RGB, or ``None`` for RGBA.
        samples: supersampling sub-samples per pixel (1: none, or 4, 9, ...; :data:`torch_arelief.defaults.SAMPLES`).
        outline: the outline width in pixels of every style (0: none); ``None``: each style's registry default.
        projection: ``"perspective"`` or ``"orthographic"`` for drawn views.
        num_scales: smoothed-normal scales of the exaggerated style (default 4).
        cache_dir: the curvature cache folder (default: ``$ARELIEF_CACHE`` or ``~/.cache/torch_arelief``).
        threads: torch threads per worker (fixed, so pictures never depend on the worker count).
        chunk: views rasterised per camera batch.
    """

    styles: tuple[str, ...] = DEFAULT_STYLES
    size: tuple[int, int] = (256, 256)
    views: int = 4
    seed: int = 0
    cameras: tuple[ViewSpec, ...] | None = None
    sampler: ViewSampler = field(default_factory=ViewSampler)
    gbuffers: bool = False
    sigma: float | None = None
    scale: float | None = None
    arms: tuple[tuple[str, str], ...] = ()
    background: Any = 1.0
    samples: int = defaults.SAMPLES
    outline: float | None = None
    projection: str = "perspective"
    num_scales: int | None = None
    cache_dir: str | None = None
    threads: int = 1
    chunk: int = 8

    # -------------------------------------------------------------- validation
    def validate(self) -> BatchConfig:
        """Check every setting (and load each ARM once) so bad input fails before any work.

        Raises:
            ParameterError, ARMError: the first bad setting, naming it.
        """

        if not self.styles:
            raise ParameterError("--styles: expected at least one style, got none")
        bad = [s for s in self.styles if s not in SHADING_STYLES]
        if bad:
            raise ParameterError(f"--styles: unknown style {bad[0]!r}: expected some of {', '.join(SHADING_STYLES)}")
        if len(set(self.styles)) != len(self.styles):
            raise ParameterError(f"--styles: a style is listed twice: {','.join(self.styles)}")
        _check_size(self.size)
        check_samples(self.samples)
        check_outline_width(self.outline, "--outline")
        if self.cameras is None and (
            isinstance(self.views, bool) or not isinstance(self.views, int) or not 1 <= self.views <= MAX_VIEWS
        ):
            raise ParameterError(f"--views: expected an int in [1, {MAX_VIEWS}], got {self.views!r}")
        if self.cameras is not None and len(self.cameras) > MAX_VIEWS:
            raise ParameterError(f"--cameras: expected at most {MAX_VIEWS} cameras, got {len(self.cameras)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**64:
            # the generator takes 64 bits: beyond (or below 0) two seeds would silently draw the same views
            raise ParameterError(f"--seed: expected an int in [0, 2^64), got {self.seed!r}")
        if self.cameras is not None and not self.cameras:
            raise ParameterError("--cameras: expected at least one camera, got none")
        for name in ("sigma", "scale"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"--{name}: expected a number > 0, got {v!r}")
        if self.projection not in ("perspective", "orthographic"):
            raise ParameterError(f"--projection: expected perspective or orthographic, got {self.projection!r}")
        if self.num_scales is not None and (not isinstance(self.num_scales, int) or self.num_scales < 1):
            raise ParameterError(f"--scales: expected an int >= 1, got {self.num_scales!r}")
        if not isinstance(self.threads, int) or self.threads < 1:
            raise ParameterError(f"--threads: expected an int >= 1, got {self.threads!r}")
        for style, spec in self.arms:
            if style not in self.styles:
                raise ParameterError(f"--arm: style {style!r} is not rendered (--styles {','.join(self.styles)})")
            if STYLES[style].arm is None:
                raise ParameterError(f"--arm: the {style} style takes no ARM")
            load_arm(spec)  # unknown preset or unreadable PNG: its own typed error, now
        for style in self.styles:
            if STYLES[style].arm is not None and style not in dict(self.arms):
                load_arm(None, DEFAULT_ARMS[style])
        return self

    def arm_for(self, style: str) -> str | None:

        return dict(self.arms).get(style, DEFAULT_ARMS.get(style))

    @property
    def exaggerated_scales(self) -> int | None:
        """Smoothed-normal scales to rasterise (only when the exaggerated style is rendered)."""
        if "exaggerated" not in self.styles:
            return None

        return self.num_scales if self.num_scales is not None else DEFAULT_NUM_SCALES

    def view_specs(self, content_hash: str) -> list[ViewSpec]:
        """The views of the mesh whose content hash is ``content_hash``."""
        if self.cameras is not None:
            return list(self.cameras)
        return self.sampler.draw(self.views, self.seed, content_hash)

    def settings(self) -> dict[str, Any]:
        """What decides the outputs, as JSON (``batch.json``): a resumed run must match it."""
        arms = {}
        for s in self.styles:
            spec = self.arm_for(s)
            if spec is not None and Path(spec).is_file():
                spec = str(Path(spec).resolve())
            arms[s] = spec
        return {
            "styles": list(self.styles),
            "size": list(self.size),
            "views": None if self.cameras is not None else self.views,
            "seed": None if self.cameras is not None else self.seed,
            "cameras": specs_to_json(self.cameras) if self.cameras is not None else None,
            "sampler": None
            if self.cameras is not None
            else {k: list(v) if isinstance(v, tuple) else v for k, v in vars(self.sampler).items()},
            "gbuffers": self.gbuffers,
            "sigma": self.sigma,
            "scale": self.scale,
            "arms": arms,
            "background": list(self.background) if isinstance(self.background, tuple) else self.background,
            "samples": self.samples,
            "outline": self.outline,
            "projection": self.projection,
            "num_scales": self.exaggerated_scales,
            "threads": self.threads,
        }


def parse_arms(text: str | None, styles: Sequence[str]) -> tuple[tuple[str, str], ...]:
    """``--arm``: one spec for every style with an ARM, or ``style=spec,style=spec``."""
    if not text:
        return ()
    if "=" not in text:
        return tuple((s, text) for s in styles if s != "lambert")
    out: dict[str, str] = {}
    for part in text.split(","):
        style, sep, spec = part.partition("=")
        if not sep or not style.strip() or not spec.strip():
            raise ParameterError(f"--arm: expected SPEC or STYLE=SPEC,STYLE=SPEC, got {text!r}")
        out[style.strip()] = spec.strip()
    return tuple(out.items())
