"""Helpers run in subprocesses by tests/test_train.py (data-parallel and kill/resume runs)."""

from __future__ import annotations

import json
import os
import sys

import torch
from torch import nn


class Synthetic(torch.utils.data.Dataset):
    """Deterministic tiny regression data: item i is a fixed random image and a smooth target."""

    seed = 0
    epoch = 0

    def __init__(self, n: int = 24, size: int = 8) -> None:
        g = torch.Generator().manual_seed(1234)
        self.x = torch.randn(n, 2, size, size, generator=g)
        self.y = torch.tanh(self.x[:, :1] * 0.7 - self.x[:, 1:] * 0.3)

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"x": self.x[i], "y": self.y[i]}


def tiny_model() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Conv2d(2, 4, 3, padding=1), nn.GroupNorm(2, 4), nn.SiLU(), nn.Conv2d(4, 1, 3, padding=1))


def loss_fn(model: nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    d = model(batch["x"]) - batch["y"]
    return (d * d).mean(dim=(1, 2, 3)).mean()


def run(out: str, steps: int, batch: int, resume: bool, every: int = 1, slow: float = 0.0) -> list[float]:
    import time

    from torch_arelief.train.loop import train_model

    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    hook = (lambda s, l: time.sleep(slow)) if slow else None
    res = train_model(
        tiny_model(),
        Synthetic(),
        loss_fn,
        steps=steps,
        batch_size=batch,
        lr=0.02,
        out=out,
        config={"model": "tiny"},
        seed=3,
        resume=resume,
        checkpoint_every=every,
        progress=False,
        on_step=hook,
    )
    torch.save(res.model.state_dict(), os.path.join(out, f"final-{res.resumed_from}.pt"))
    return [h["loss"] for h in res.history]


def ddp_main(rank: int, world_size: int, init_file: str, out: str, steps: int, batch: int) -> None:
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world_size)
    try:
        losses = run(out, steps, batch, resume=False, every=steps)
        if rank == 0:
            with open(os.path.join(out, "losses.json"), "w") as fh:
                json.dump(losses, fh)
    finally:
        dist.destroy_process_group()


if __name__ == "__main__":
    # python tests/_train_worker.py OUT STEPS BATCH RESUME SLOW
    out, steps, batch, resume, slow = (
        sys.argv[1],
        int(sys.argv[2]),
        int(sys.argv[3]),
        sys.argv[4] == "1",
        float(sys.argv[5]),
    )
    run(out, steps, batch, resume, every=1, slow=slow)
