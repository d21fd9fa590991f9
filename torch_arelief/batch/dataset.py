"""Read a batch back: :class:`BatchDataset`, a ``torch.utils.data.Dataset`` over ``manifest.jsonl``."""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from ..errors import ParameterError
from ..imageio import load_image

__all__ = ["BatchDataset", "read_manifest"]


def read_manifest(out: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Every record of ``OUT/manifest.jsonl`` (items and failures), in file order.

    Raises:
        ParameterError: no manifest there, or a line that is not JSON.
    """
    path = Path(out) / "manifest.jsonl"
    if not path.is_file():
        raise ParameterError(f"{out}: no manifest.jsonl (expected the output folder of 'arelief batch')")
    recs = []
    with open(path, encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                recs.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ParameterError(f"{path}:{n}: not a JSON line ({exc.msg})") from None
            except RecursionError:
                raise ParameterError(f"{path}:{n}: the JSON line nests too deep to be a manifest record") from None
    return recs


def _confined(root: Path, rel: Any, where: str) -> Path:
    """``root / rel``, refused unless ``rel`` is a relative path that stays inside ``root`` (links resolved)."""
    if not isinstance(rel, str) or not rel or os.path.isabs(rel) or "\0" in rel:
        raise ParameterError(f"{where}: expected a path relative to the batch folder, got {rel!r}")
    p = root / rel
    base = root.resolve()
    if ".." in Path(rel).parts or not p.resolve().is_relative_to(base):
        raise ParameterError(f"{where}: the path {rel!r} leads outside the batch folder {root}; refused")
    return p


class BatchDataset(torch.utils.data.Dataset):
    """The items (mesh, view) of an ``arelief batch`` output folder, as tensors.

    Args:
        root: the batch's output folder (``-o OUT``).
        styles: the styles to load (default: every style of the batch).
        gbuffer: also load each item's G-buffer (needs ``--gbuffers``);
            default: when the batch has them.
        transform: applied to each sample dict before it is returned.

    Each sample is a dict:

    - ``"images"``: ``{style: (C, H, W) float32 in [0, 1]}`` (C = 3, or 4
      with a transparent background), the PNGs as written;
    - ``"gbuffer"`` (when loaded): ``{"normal": (3, H, W), "convexity": (2, H, W),
      "depth": (1, H, W), "position": (3, H, W), "mask": (1, H, W), and the
      extras ("curvature": (2, H, W), "smoothed_normals": ...)}``, float32,
      exactly the ``.npz`` arrays (the fields of :class:`~torch_arelief.GBuffer`);
    - ``"light"``: ``(3,)`` camera-space direction towards the light;
    - ``"eye"``, ``"target"``, ``"up"``: ``(3,)`` world-space camera;
    - ``"scale"``: ``{style: L0}`` the curvedness normalisation each image used;
    - ``"index"``: int, ``"id"``: ``"<mesh id>/v<view>"``, ``"mesh"``: the mesh path.

    The default ``collate_fn`` of a ``DataLoader`` batches these (strings into
    lists). :attr:`records` holds the manifest lines of the items,
    :attr:`failures` those of the meshes that failed.

    Raises:
        ParameterError: no manifest, a style the batch did not render, or
            ``gbuffer=True`` for a batch without G-buffers.

    Example:
        >>> ds = BatchDataset("out/")  # doctest: +SKIP
        >>> ds[0]["images"]["cel"].shape  # doctest: +SKIP
        torch.Size([3, 256, 256])
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        styles: Sequence[str] | None = None,
        *,
        gbuffer: bool | None = None,
        transform: Callable[[dict[str, Any]], Any] | None = None,
    ) -> None:
        self.root = Path(root)
        recs = read_manifest(self.root)
        self.records: list[dict[str, Any]] = [r for r in recs if isinstance(r, dict) and r.get("kind") == "item"]
        self.failures: list[dict[str, Any]] = [r for r in recs if isinstance(r, dict) and r.get("kind") == "failure"]
        for r in self.records:  # every path the items name stays inside root: checked once, before any read
            where = f"{self.root / 'manifest.jsonl'}: item {r.get('id')!r}"
            images = r.get("images")
            if not isinstance(images, dict):
                raise ParameterError(f"{where}: expected an 'images' object, got {type(images).__name__}")
            for rel in images.values():
                _confined(self.root, rel, where)
            if r.get("gbuffer"):
                _confined(self.root, r["gbuffer"], where)
        rendered = list(self.records[0]["images"]) if self.records else []
        try:  # the order the batch was asked for (the manifest's keys are sorted)
            asked = json.loads((self.root / "batch.json").read_text(encoding="utf-8"))["settings"]["styles"]
            if sorted(asked) == sorted(rendered):
                rendered = list(asked)
        except (OSError, ValueError, KeyError, TypeError):
            pass
        if styles is None:
            styles = rendered
        else:
            styles = list(styles)
            missing = [s for s in styles if self.records and s not in rendered]
            if missing:
                raise ParameterError(
                    f"styles: the batch in {self.root} has no {missing} images (it has {', '.join(rendered)})"
                )
        self.styles = tuple(styles)
        has_gb = bool(self.records) and all(r.get("gbuffer") for r in self.records)
        if gbuffer and self.records and not has_gb:
            raise ParameterError(f"gbuffer: the batch in {self.root} has no G-buffers (render it with --gbuffers)")
        self.gbuffer = has_gb if gbuffer is None else bool(gbuffer)
        self.transform = transform

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, index: int) -> Any:

        if not -len(self) <= index < len(self):
            raise IndexError(f"BatchDataset: index {index} out of range for {len(self)} items")
        rec = self.records[index]
        cam = rec["camera"]
        sample: dict[str, Any] = {
            "index": index % len(self),
            "id": rec["id"],
            "mesh": rec["mesh"]["path"],
            "images": {s: load_image(_confined(self.root, rec["images"][s], rec["id"])) for s in self.styles},
            "light": torch.tensor(rec["light"]["direction"], dtype=torch.float32),
            "eye": torch.tensor(cam["eye"], dtype=torch.float32),
            "target": torch.tensor(cam["target"], dtype=torch.float32),
            "up": torch.tensor(cam["up"], dtype=torch.float32),
            "scale": {s: float(rec["styles"][s]["scale"]) for s in self.styles},
        }
        if self.gbuffer:
            import numpy as np

            with np.load(_confined(self.root, rec["gbuffer"], rec["id"]), allow_pickle=False) as z:
                sample["gbuffer"] = {
                    (k[len("extra_") :] if k.startswith("extra_") else k): torch.from_numpy(
                        np.ascontiguousarray(z[k][0])
                    )
                    for k in z.files
                }
        return self.transform(sample) if self.transform is not None else sample

    def __repr__(self) -> str:
        return (
            f"BatchDataset({str(self.root)!r}, {len(self)} items, styles={list(self.styles)}, "
            f"gbuffer={self.gbuffer}, {len(self.failures)} failed meshes)"
        )
