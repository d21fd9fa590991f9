"""Issue #30: security and reliability, round 2 (one test or more per class)."""
from __future__ import annotations

import os
import pickle
from pathlib import Path

import pytest
import torch

from torch_arelief.errors import CheckpointError


# ---------------------------------------------------------------- 1. checkpoints run no code
class _Payload:
    def __init__(self, target: str) -> None:
        self.target = target

    def __reduce__(self):  # type: ignore[override]
        return (Path.write_text, (Path(self.target), "pwned"))


def test_hostile_checkpoint_runs_nothing(tmp_path: Path) -> None:
    from torch_arelief.train.checkpoint import load_checkpoint

    target = tmp_path / "pwned.txt"
    ck = tmp_path / "checkpoint.pt"
    torch.save({"format": 1, "evil": _Payload(str(target))}, ck)
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(ck)
    assert not target.exists()


def test_raw_pickle_checkpoint_runs_nothing(tmp_path: Path) -> None:
    from torch_arelief.train.checkpoint import load_checkpoint

    target = tmp_path / "pwned.txt"
    ck = tmp_path / "checkpoint.pt"
    ck.write_bytes(pickle.dumps(_Payload(str(target))))
    with pytest.raises(CheckpointError):
        load_checkpoint(ck)
    assert not target.exists()


def test_checkpoint_round_trips_rng_states(tmp_path: Path) -> None:
    import random

    import numpy as np

    from torch_arelief.train import loop
    from torch_arelief.train.checkpoint import load_checkpoint, save_checkpoint

    state = loop._rng_state()
    save_checkpoint(tmp_path / "c.pt", {"rng": [state], "step": 3}, {"a": 1})
    a = (torch.rand(1).item(), np.random.rand(), random.random())
    ck = load_checkpoint(tmp_path / "c.pt", {"a": 1})
    loop._set_rng_state(ck["rng"][0])
    assert (torch.rand(1).item(), np.random.rand(), random.random()) == a
