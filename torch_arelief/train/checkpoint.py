"""Atomic, resumable training checkpoints.

A checkpoint is one ``torch.save`` file holding the model, the optimiser, the
scheduler, the step, the data pipeline's state (seed and position of the
sample stream: :class:`~torch_arelief.train.data.StepBatchSampler` restarts
from it), every process's RNG states, the loss history, the run's config and
the library version. It is written through
:func:`~torch_arelief.atomic.atomic_write` (temporary file in the same folder,
fsync, rename), so a run killed at any moment, SIGKILL included, leaves the
previous checkpoint intact. :func:`load_checkpoint` refuses, with a
:class:`~torch_arelief.errors.CheckpointError`, a file written by another
config or another version of the library.

A checkpoint holds tensors and plain Python values only (the numpy RNG state
is stored as a tensor) and is read with ``torch.load(weights_only=True)``: a
file that holds anything else, a pickle whose ``__reduce__`` would run code
included, is refused with a :class:`~torch_arelief.errors.CheckpointError`
and nothing in it runs.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from .._version import __version__
from ..atomic import atomic_write
from ..errors import CheckpointError

__all__ = ["FORMAT", "config_hash", "save_checkpoint", "load_checkpoint"]

#: Bumped when the checkpoint layout changes.
FORMAT = 1


def _version() -> str:
    return __version__


def _canonical(config: Mapping[str, Any]) -> str:
    try:
        return json.dumps(config, sort_keys=True, default=str)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"config: expected a JSON-like mapping, got {config!r} ({exc})") from None


def config_hash(config: Mapping[str, Any]) -> str:
    """A short SHA-256 of the canonical JSON of ``config``."""
    return hashlib.sha256(_canonical(config).encode()).hexdigest()[:16]


def save_checkpoint(path: str | os.PathLike[str], state: Mapping[str, Any], config: Mapping[str, Any]) -> Path:
    """Write ``state`` (model, optimizer, ... as plain objects) with the config and version, atomically."""
    payload = dict(state)
    payload.update(
        format=FORMAT, version=_version(), config=json.loads(_canonical(config)), config_hash=config_hash(config)
    )
    with atomic_write(path) as tmp:
        torch.save(payload, tmp)
    return Path(path)


def load_checkpoint(path: str | os.PathLike[str], config: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Read a checkpoint, checking that it belongs to this run.

    Args:
        path: the file.
        config: the config of the run that wants to resume; ``None`` skips the check.

    Raises:
        CheckpointError: missing or unreadable file, another format, another
            library version, or another config (the message names the keys that differ).
    """
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such checkpoint")
    try:
        # weights_only: tensors and plain containers only, so a hostile file
        # (a pickle whose __reduce__ runs code) is refused before anything runs.
        data = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure to read is a bad checkpoint
        raise CheckpointError(f"{p}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or "format" not in data:
        raise CheckpointError(f"{p}: not a torch_arelief checkpoint (no format field)")
    if data["format"] != FORMAT:
        raise CheckpointError(f"{p}: expected checkpoint format {FORMAT}, got {data['format']}")
    if data.get("version") != _version():
        raise CheckpointError(
            f"{p}: written by torch_arelief {data.get('version')}, this is {_version()}; "
            "resume with the version that wrote it or start a new run"
        )
    if config is not None:
        want = json.loads(_canonical(config))
        have = data.get("config", {})
        if want != have:
            keys = sorted(k for k in set(want) | set(have) if want.get(k) != have.get(k))
            diff = ", ".join(f"{k}: checkpoint {have.get(k)!r} vs run {want.get(k)!r}" for k in keys)
            raise CheckpointError(f"{p}: written by another config ({diff}); use another --out or the same settings")
    return data
