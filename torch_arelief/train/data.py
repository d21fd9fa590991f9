"""Rendered training data: random views of meshes, G-buffers made on the fly in DataLoader workers.

Two pitfalls shape this module (both measured on this project's machines):

- forking a process after its parent made an llvmpipe EGL context hung, so
  the dataset makes its :class:`~torch_arelief.GLRasterizer` lazily, on the
  first item a process renders, and the parent never needs one: with
  ``num_workers >= 1`` only the workers ever touch OpenGL (and
  :func:`~torch_arelief.train.train_model` *spawns* its workers for this
  dataset: a caller may have made a context before, as the test suite's
  EGL probe does);
- a :class:`~torch_arelief.Mesh` pickles without its GL buffers, so meshes
  (or paths) travel to workers, and each worker uploads its own.

Curvature comes from the on-disk cache
(:func:`~torch_arelief.geometry.cache.cached_principal_curvatures`): call
:meth:`RenderedViews.prepare` once in the parent (no GL needed) and every
worker of every run reads it instead of recomputing.

**Reproducibility.** Item ``i`` of epoch ``e`` (the dataset accepts any index
``k >= 0`` and reads it as ``e = k // length``, ``i = k % length``) draws its
mesh, camera and light from a generator seeded with ``(seed, e, i)`` alone:
the same view whatever the number of workers, the worker it lands on or the
process (rank) that renders it, and a resumed run renders exactly the views
the interrupted one would have. Workers' own global RNGs are seeded from
``(seed, epoch, worker id)`` by :func:`worker_init_fn` for any randomness a
user's target adds.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from .. import defaults
from ..batch.dataset import BatchDataset
from ..checks import check_int, check_samples
from ..errors import DTypeError, ParameterError, ShapeError
from ..gbuffer import GBuffer
from ..geometry.cache import cached_principal_curvatures
from ..geometry.denoise import denoised_mesh
from ..geometry.mesh import Mesh, load_mesh
from ..geometry.refine import display_levels, display_mesh
from ..geometry.scene import builtin_scene
from ..relief import auto_scale
from ..render.camera import Camera
from ..render.rasterizer import GLRasterizer, _check_size
from ..styles.base import StyleBase, reads_light
from .distributed import check_global_batch

__all__ = [
    "RenderedViews",
    "BatchViews",
    "StyleTarget",
    "StepBatchSampler",
    "mesh_free_inputs",
    "worker_init_fn",
    "item_seed",
]


def item_seed(*keys: int) -> int:
    """A 63-bit seed mixed from integers (numpy's SeedSequence: well spread, stable across versions)."""
    state = np.random.SeedSequence([int(k) & 0xFFFFFFFF for k in keys]).generate_state(2, np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1])) & ((1 << 63) - 1)


def worker_init_fn(worker_id: int) -> None:
    """Seed a DataLoader worker's global RNGs from the dataset's ``(seed, epoch)`` and the worker id."""
    info = torch.utils.data.get_worker_info()
    ds = getattr(info, "dataset", None)
    seed = item_seed(getattr(ds, "seed", 0), getattr(ds, "epoch", 0), worker_id, 0xC0FFEE)
    torch.manual_seed(seed)
    np.random.seed(seed % (1 << 32))
    import random

    random.seed(seed)


class StyleTarget:
    """A picklable target maker: ``style(gbuffer, light=...)`` under ``no_grad``, one item at a time.

    Args:
        style: a style module (``CelShading``, ``XToonShading``, ...) run on the
            rendered G-buffer, i.e. with the *mesh* curvature.
        fit_scale: fit the curvedness normalisation ``L0`` to every view
            (:func:`~torch_arelief.relief.auto_scale`, as ``arelief batch`` does
            without ``--scale``) instead of the style's fixed one.

    Raises:
        ParameterError: ``fit_scale=True`` for a style without a curvedness scale.
    """

    def __init__(self, style: torch.nn.Module, *, fit_scale: bool = False) -> None:
        self.style = style
        self.fit_scale = bool(fit_scale)
        self._takes_light = reads_light(style)
        # The library's styles keep sigma and L0 on themselves; a module of one's own may keep them
        # in a ``relief`` submodule.
        self._holder = getattr(style, "relief", style)
        # a style without an ARM (Lambert) computes no descriptor: its sigma and L0 are unused
        descriptor_free = isinstance(style, StyleBase) and style.arm is None
        if self.fit_scale and (
            descriptor_free or not (hasattr(self._holder, "scale") and hasattr(self._holder, "sigma"))
        ):
            raise ParameterError(
                f"fit_scale: {type(style).__name__} has no curvedness scale to fit "
                "(expected .scale and .sigma, or .relief.scale)"
            )

    def __call__(self, g: GBuffer, light: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            if self.fit_scale:
                holder = self._holder
                kept = holder.scale
                holder.scale = auto_scale(g.normal, g.mask, holder.sigma)
                try:
                    return self._run(g, light)
                finally:
                    holder.scale = kept
            return self._run(g, light)

    def _run(self, g: GBuffer, light: torch.Tensor) -> torch.Tensor:
        if self._takes_light:
            return self.style(g, light=light.view(1, 3))
        return self.style(g)


def mesh_free_inputs(normal: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``(B, 5, H, W)`` network input from what any renderer has: camera-space normal, depth, mask.

    Depth is standardised per image over its foreground (zero mean, unit
    standard deviation, 0 on the background), so the input says nothing about
    the mesh's size or distance; there is no curvature in it.
    """
    m = mask.to(normal.dtype)
    n = m.sum(dim=(1, 2, 3), keepdim=True).clamp_min(1.0)
    mean = (depth * m).sum(dim=(1, 2, 3), keepdim=True) / n
    var = (((depth - mean) * m) ** 2).sum(dim=(1, 2, 3), keepdim=True) / n
    z = (depth - mean) / torch.sqrt(var + 1e-12) * m
    return torch.cat([normal * m, z, m], dim=1)


def _as_range(value: Any, name: str) -> tuple[float, float]:
    if isinstance(value, (int, float)):
        return float(value), float(value)
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a number or a (low, high) pair, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ParameterError(f"{name}: expected finite low <= high, got {value!r}")
    return lo, hi


class RenderedViews(Dataset):
    """Random views of a list of meshes, each item a freshly rendered G-buffer (and a target).

    Args:
        meshes: mesh files or :class:`~torch_arelief.Mesh` objects (``None`` in
            the list: the built-in scene). Paths are loaded lazily in each process.
        size: ``(H, W)`` or one int.
        length: items per epoch.
        seed: the run's data seed (see the module docstring).
        target: ``f(gbuffer, light) -> (1, C, H, W)`` picture per item (for
            example :class:`StyleTarget`), or ``None``.
        yaw, pitch: camera angles in degrees around the mesh (a range or a fixed value).
        margin: :meth:`Camera.fit` margin range (zoom variation).
        light_azimuth, light_elevation: light angles in degrees (camera space).
        weights: optional per-mesh sampling weights (the "mesh subset": 0 leaves one out).
        cache_dir: curvature cache folder (default: the library's).
        samples: supersampling sub-samples per pixel of the rasterizer: 1 is none, a square
            4, 9, ..., 64 supersamples (default :data:`torch_arelief.defaults.SAMPLES`, 4: 2x2).
        fixed: a finite pool of ``length`` views: item ``i`` is the same view in
            every epoch, rendered once per process and kept in memory (for small
            runs on slow machines); default: every epoch draws new views.

    Each item is a dict of tensors: ``normal (3, H, W)``, ``convexity (2, H, W)``,
    ``depth (1, H, W)``, ``mask (1, H, W)``, ``light (3,)``, ``target (C, H, W)``
    (with a target), ``mesh`` (index), ``index``.
    """

    def __init__(
        self,
        meshes: Sequence[Any],
        size: int | tuple[int, int] = 128,
        *,
        length: int = 1024,
        seed: int = 0,
        target: Callable[[GBuffer, torch.Tensor], torch.Tensor] | None = None,
        yaw: Any = (0.0, 360.0),
        pitch: Any = (-20.0, 60.0),
        margin: Any = (0.02, 0.35),
        light_azimuth: Any = (-60.0, 60.0),
        light_elevation: Any = (10.0, 70.0),
        weights: Sequence[float] | None = None,
        cache_dir: str | os.PathLike[str] | None = None,
        samples: int = defaults.SAMPLES,
        fixed: bool = False,
    ) -> None:
        if isinstance(meshes, (str, os.PathLike)) or not isinstance(meshes, Sequence) or len(meshes) == 0:
            raise ParameterError(f"meshes: expected a non-empty list of meshes or mesh files, got {meshes!r}")
        self.sources = list(meshes)

        self.size = _check_size(size)
        self.length = check_int(length, "length", minimum=1)
        self.seed = check_int(seed, "seed", minimum=0)
        self.target = target
        self.yaw, self.pitch = _as_range(yaw, "yaw"), _as_range(pitch, "pitch")
        self.margin = _as_range(margin, "margin")
        self.light_azimuth = _as_range(light_azimuth, "light_azimuth")
        self.light_elevation = _as_range(light_elevation, "light_elevation")
        w = np.ones(len(self.sources)) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (len(self.sources),) or not np.all(np.isfinite(w)) or (w < 0).any() or w.sum() <= 0:
            raise ParameterError(
                f"weights: expected {len(self.sources)} non-negative weights, not all 0, got {weights!r}"
            )
        self.weights = torch.as_tensor(w / w.sum())
        self.cache_dir = cache_dir
        check_samples(samples)
        self.samples = samples
        self.fixed = bool(fixed)
        self._items: dict[int, dict[str, Any]] = {}
        self.epoch = 0
        self._meshes: dict[int, Any] = {}
        self._raster: Any = None
        self.renders = 0  # items rendered by this process (tests and benchmarks read it)

    # ------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_raster"] = None  # a GL context belongs to one process: each worker makes its own
        state["_items"] = {}
        return state

    def __len__(self) -> int:
        return self.length

    def set_epoch(self, epoch: int) -> None:
        self.epoch = check_int(epoch, "epoch", minimum=0)

    # -------------------------------------------------------------- meshes
    def mesh(self, i: int) -> Any:
        """The ``i``-th mesh, loaded (and its curvature read from the disk cache) on first use."""
        m = self._meshes.get(i)
        if m is None:
            src = self.sources[i]
            if src is None:
                m = builtin_scene()
            elif isinstance(src, Mesh):
                m = src
            elif isinstance(src, (str, os.PathLike)):
                m = load_mesh(src)
            else:
                raise DTypeError(f"meshes[{i}]: expected a Mesh, a path or None, got {type(src).__name__}")
            cached_principal_curvatures(m, self.cache_dir)
            m = self._meshes[i] = m
        return m

    def prepare(self) -> RenderedViews:
        """Load every mesh and fill the curvature cache, without any GL (call before starting workers)."""
        for i in range(len(self.sources)):
            self.mesh(i)
        return self

    # --------------------------------------------------------------- views
    def view(self, index: int) -> dict[str, Any]:
        """The random parameters of item ``index``: ``{"mesh", "yaw", "pitch", "margin", "light"}``."""
        index = check_int(index, "index", minimum=0)
        epoch, i = divmod(index, self.length)
        if self.fixed:
            epoch = -self.epoch
        gen = torch.Generator().manual_seed(item_seed(self.seed, epoch + self.epoch, i))
        u = torch.rand(6, generator=gen, dtype=torch.float64).tolist()
        k = int(torch.multinomial(self.weights, 1, generator=gen))

        def lerp(r: tuple[float, float], t: float) -> float:
            return r[0] + (r[1] - r[0]) * t

        az, el = math.radians(lerp(self.light_azimuth, u[3])), math.radians(lerp(self.light_elevation, u[4]))
        light = torch.tensor([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])
        return {
            "mesh": k,
            "yaw": lerp(self.yaw, u[0]),
            "pitch": lerp(self.pitch, u[1]),
            "margin": lerp(self.margin, u[2]),
            "light": light,
        }

    def render(self, index: int) -> tuple[GBuffer, dict[str, Any]]:
        """The G-buffer ``(1, ., H, W)`` of item ``index`` and its view parameters."""

        p = self.view(index)
        mesh = self.mesh(p["mesh"])
        if self._raster is None:
            self._raster = GLRasterizer(self.size, samples=self.samples)
        h, w = self.size
        cam = Camera.fit(mesh, yaw=p["yaw"], pitch=p["pitch"], margin=p["margin"], aspect=w / h)
        # the G-buffer pipeline.rasterize (arelief render, the inference path) gives for this camera: a
        # noisy scan denoised at its own noise, a low-poly mesh refined for display (cached per mesh)
        shaded, k, threshold = denoised_mesh(mesh)  # the curvature cached by mesh(): no refit
        shown, k, _, _ = display_mesh(shaded, k, display_levels(shaded, cam, self.size))
        g = self._raster(shown, cam, curvature=k, planar_threshold=threshold)
        self.renders += 1
        return g, p

    def __getitem__(self, index: int) -> dict[str, Any]:
        if self.fixed:
            key = int(index) % self.length
            hit = self._items.get(key)
            if hit is None:
                hit = self._items[key] = self._make(key)
            return dict(hit, index=int(index))
        return self._make(int(index))

    def _make(self, index: int) -> dict[str, Any]:
        g, p = self.render(index)
        item: dict[str, Any] = {
            "normal": g.normal[0],
            "convexity": g.convexity[0],
            "depth": g.depth[0],
            "mask": g.mask[0],
            "light": p["light"].to(g.dtype),
            "mesh": p["mesh"],
            "index": int(index),
        }
        if self.target is not None:
            item["target"] = self.target(g, p["light"].to(g.dtype))[0]
        return item


class BatchViews(Dataset):
    """What ``arelief batch --gbuffers`` wrote, as training items shaped like :class:`RenderedViews`'.

    A thin adaptor over :class:`~torch_arelief.batch.BatchDataset`: each item
    is the same dict of tensors a :class:`RenderedViews` item is (``normal
    (3, H, W)``, ``convexity (2, H, W)``, ``depth (1, H, W)``, ``mask (1, H, W)``,
    ``light (3,)``, ``target (C, H, W)``, ``mesh`` (an index into
    :attr:`sources`), ``index``), read from the batch's G-buffer ``.npz`` and
    picture, so :func:`~torch_arelief.train.train_model`, the example's loss and
    its ``mesh_free_inputs`` take either. Nothing is rendered: no GL anywhere.

    Args:
        root: the batch's output folder (``arelief batch ... --gbuffers -o ROOT``).
        style: the style whose pictures are the targets (one the batch rendered).
        target: ``None`` (default): the batch's picture of ``style``, as written
            (its background, its per-view curvedness scale ``L0``); or
            ``f(gbuffer, light) -> (1, C, H, W)`` (e.g. :class:`StyleTarget`) to
            compute the target from the stored G-buffer instead.
        channels: channels of the target: ``None`` keeps the picture's; ``1``
            turns a grey picture (stored as RGB) into one channel, refusing a
            coloured one.

    Attributes:
        sources: the batch's mesh paths, in order of first appearance (``item["mesh"]`` indexes them).
        scales: the curvedness normalisation ``L0`` of every item's ``style`` picture.
        batch: the underlying :class:`~torch_arelief.batch.BatchDataset`.

    Raises:
        ParameterError: no manifest in ``root``, a batch without G-buffers or
            without items, a style it did not render, a bad ``channels``.
        ShapeError: ``channels=1`` and a picture that is not grey.
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        style: str = "cel",
        *,
        target: Callable[[GBuffer, torch.Tensor], torch.Tensor] | None = None,
        channels: int | None = None,
    ) -> None:

        if not isinstance(style, str):
            raise ParameterError(f"style: expected a style name the batch rendered, got {style!r}")
        self.batch = BatchDataset(root, [style], gbuffer=True)
        if len(self.batch) == 0:
            raise ParameterError(f"{root}: the batch has no items (failed meshes: {len(self.batch.failures)})")
        if channels is not None and channels not in (1, 3, 4):
            raise ParameterError(f"channels: expected None, 1, 3 or 4, got {channels!r}")
        self.root, self.style, self.target, self.channels = Path(root), style, target, channels
        paths = [r["mesh"]["path"] for r in self.batch.records]
        self.sources: list[str] = list(dict.fromkeys(paths))
        self._mesh_index = {p: i for i, p in enumerate(self.sources)}
        self.scales = [float(r["styles"][style]["scale"]) for r in self.batch.records]
        self.seed, self.epoch = 0, 0  # read by worker_init_fn
        self.length = len(self.batch)

    def __len__(self) -> int:
        return self.length

    def _picture(self, image: torch.Tensor, index: int) -> torch.Tensor:
        if self.channels is None or self.channels == image.shape[0]:
            return image
        if self.channels == 1:
            rgb = image[:3]
            if rgb.shape[0] == 3 and float((rgb - rgb[:1]).abs().max()) > 1.5 / 255:
                raise ShapeError(
                    f"channels=1: the {self.style!r} picture of item {index} "
                    f"({self.batch.records[index]['id']}) is not grey"
                )
            return rgb[:1]
        if self.channels == 3 and image.shape[0] in (1, 4):
            return image[:1].expand(3, -1, -1).clone() if image.shape[0] == 1 else image[:3]
        raise ParameterError(f"channels={self.channels}: cannot make that of a {image.shape[0]}-channel picture")

    def __getitem__(self, index: int) -> dict[str, Any]:
        i = int(index) % self.length  # indices past the end are later epochs (StepBatchSampler)
        s = self.batch[i]
        gb = s["gbuffer"]
        h, w = gb["normal"].shape[-2:]
        depth = gb.get("depth", torch.zeros(1, h, w))
        item: dict[str, Any] = {
            "normal": gb["normal"],
            "convexity": gb["convexity"],
            "depth": depth,
            "mask": gb["mask"],
            "light": s["light"],
            "mesh": self._mesh_index[s["mesh"]],
            "index": int(index),
        }
        if self.target is None:
            item["target"] = self._picture(s["images"][self.style], i)
        else:
            g = GBuffer.from_tensors(gb["normal"], convexity=gb["convexity"], mask=gb["mask"], depth=depth)
            item["target"] = self.target(g, s["light"])[0]
        return item

    def __repr__(self) -> str:
        return f"BatchViews({str(self.root)!r}, style={self.style!r}, {self.length} items, {len(self.sources)} meshes)"


class StepBatchSampler(Sampler[list[int]]):
    """Batches of dataset indices for steps ``start_step .. steps - 1``, this process's share of each.

    The global batch of step ``s`` is the items ``s * B .. (s + 1) * B - 1`` of
    an endless stream that walks a fresh permutation of the dataset per epoch
    (``shuffle``; seeded by ``(seed, epoch)``) and yields ``epoch * n + item``,
    which :class:`RenderedViews` reads as "item of epoch". Rank ``r`` of ``W``
    takes the ``r``-th of ``W`` equal slices. Starting at ``start_step`` gives
    exactly the batches an uninterrupted run gives from that step on.

    Args:
        n: dataset length.
        batch_size: the global batch ``B``; must be divisible by ``world_size``.
        steps: total number of steps.
        start_step: first step to yield (resume).
        rank, world_size: this process and the number of processes.
        seed: the data seed.
        shuffle: permute each epoch (else the order is 0..n-1).
    """

    def __init__(
        self,
        n: int,
        batch_size: int,
        steps: int,
        *,
        start_step: int = 0,
        rank: int = 0,
        world_size: int = 1,
        seed: int = 0,
        shuffle: bool = True,
    ) -> None:

        self.n = check_int(n, "n", minimum=1)
        self.batch_size = check_int(batch_size, "batch_size", minimum=1)
        self.local = check_global_batch(batch_size, world_size)
        self.steps = check_int(steps, "steps", minimum=0)
        self.start_step = check_int(start_step, "start_step", minimum=0)
        self.rank, self.world_size = rank, world_size
        self.seed, self.shuffle = seed, shuffle
        self._perms: dict[int, torch.Tensor] = {}

    def _perm(self, epoch: int) -> torch.Tensor:
        p = self._perms.get(epoch)
        if p is None:
            if self.shuffle:
                g = torch.Generator().manual_seed(item_seed(self.seed, epoch, 0x5EED))
                p = torch.randperm(self.n, generator=g)
            else:
                p = torch.arange(self.n)
            self._perms = {epoch: p}  # one epoch at a time is enough
        return p

    def global_batch(self, step: int) -> list[int]:
        out = []
        for k in range(step * self.batch_size, (step + 1) * self.batch_size):
            epoch, pos = divmod(k, self.n)
            out.append(epoch * self.n + int(self._perm(epoch)[pos]))
        return out

    def __iter__(self) -> Iterator[list[int]]:
        for step in range(self.start_step, self.steps):
            b = self.global_batch(step)
            yield b[self.rank * self.local : (self.rank + 1) * self.local]

    def __len__(self) -> int:
        return max(0, self.steps - self.start_step)

    def state_dict(self) -> dict[str, int | bool]:
        return {"seed": self.seed, "batch_size": self.batch_size, "n": self.n, "shuffle": self.shuffle}


class _Endless(Dataset):
    """Read index ``epoch * n + i`` of a finite dataset as its item ``i`` (for any map-style dataset)."""

    def __init__(self, dataset: Any) -> None:
        self.dataset = dataset
        self.n = len(dataset)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, index: int) -> Any:
        return self.dataset[index % self.n]

    def __getattr__(self, name: str) -> Any:  # seed / epoch for worker_init_fn
        if name == "dataset":
            raise AttributeError(name)
        return getattr(self.dataset, name)


def _path_name(src: Any) -> str:
    if src is None:
        return "builtin_scene"
    return Path(str(getattr(src, "name", src))).stem
