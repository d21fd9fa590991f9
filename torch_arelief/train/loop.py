"""A resumable, data-parallel training loop.

:func:`train_model` runs ``steps`` optimiser steps of ``loss_fn(model, batch)``
over a map-style dataset, on one process or under ``torchrun`` (it wraps the
model in ``DistributedDataParallel`` when a process group is initialised;
each rank loads and renders only its slice of every global batch). It writes
``checkpoint.pt`` (atomically, every ``checkpoint_every`` steps and at the end)
and ``log.csv`` from rank 0, and with ``resume=True`` continues from the
checkpoint in ``out``.

**Exactness.** The loss must be a mean over the batch's items of a per-item
loss (not normalised by a batch-wide count): then DDP's gradient average over
equal per-rank slices equals the single-process gradient of the same global
batch, up to float summation order. **Bit-identical resume on CPU** holds
when the run uses the same number of threads before and after the kill,
``torch.use_deterministic_algorithms(True)`` and no source of randomness
outside the checkpoint (the data stream is a function of the seed and the
step; the torch, numpy and Python RNGs of every rank are saved).
"""

from __future__ import annotations

import csv
import io
import math
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..atomic import atomic_write
from ..checks import check_int, check_positive
from ..errors import ParameterError
from .checkpoint import load_checkpoint, save_checkpoint
from .data import StepBatchSampler, _Endless, item_seed, worker_init_fn
from .distributed import check_global_batch, world

__all__ = ["train_model", "TrainResult", "AMP_DTYPES"]

#: ``amp=`` values: autocast dtypes.
AMP_DTYPES = {"bf16": torch.bfloat16, "bfloat16": torch.bfloat16, "fp16": torch.float16, "float16": torch.float16}

CHECKPOINT = "checkpoint.pt"
LOG = "log.csv"


@dataclass
class TrainResult:
    """What :func:`train_model` returns.

    Attributes:
        model: the trained model (unwrapped from DDP).
        history: one ``{"step", "loss", "lr"}`` per step (the loss averaged over all ranks).
        step: steps done.
        resumed_from: the step the run resumed at (0 for a fresh run).
    """

    model: nn.Module
    history: list[dict[str, float]] = field(default_factory=list)
    step: int = 0
    resumed_from: int = 0


def _rng_state() -> dict[str, Any]:
    # Only tensors and plain Python values: a checkpoint is read with
    # ``weights_only=True``, which refuses numpy arrays (and so any pickle that runs code).
    kind, key, pos, has_gauss, cached = np.random.get_state()
    numpy_state = (
        str(kind),
        torch.from_numpy(np.asarray(key, dtype=np.int64)),
        int(pos),
        int(has_gauss),
        float(cached),
    )
    return {"torch": torch.get_rng_state(), "numpy": numpy_state, "python": random.getstate()}


def _set_rng_state(s: Mapping[str, Any]) -> None:
    torch.set_rng_state(s["torch"])
    kind, key, pos, has_gauss, cached = s["numpy"]
    key = key.numpy() if isinstance(key, torch.Tensor) else np.asarray(key)
    np.random.set_state((kind, key.astype(np.uint32), pos, has_gauss, cached))
    random.setstate(s["python"])


def _gather(obj: Any, world_size: int) -> list[Any]:
    if world_size == 1:
        return [obj]
    import torch.distributed as dist

    out: list[Any] = [None] * world_size
    dist.all_gather_object(out, obj)
    return out


def _write_log(path: Path, history: list[dict[str, float]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["step", "loss", "lr"])
    w.writeheader()
    for row in history:
        w.writerow({k: row[k] for k in ("step", "loss", "lr")})
    with atomic_write(path) as tmp:
        tmp.write_text(buf.getvalue())


def train_model(
    model: nn.Module,
    dataset: Any,
    loss_fn: Callable[[nn.Module, Any], torch.Tensor],
    *,
    steps: int,
    batch_size: int,
    lr: float = 2e-3,
    out: str | Path | None = None,
    config: Mapping[str, Any] | None = None,
    seed: int = 0,
    resume: bool = False,
    checkpoint_every: int = 50,
    num_workers: int = 0,
    device: str | torch.device = "cpu",
    amp: str | None = None,
    weight_decay: float = 0.0,
    shuffle: bool = True,
    progress: bool = True,
    on_step: Callable[[int, float], None] | None = None,
    collate_fn: Callable[[list[Any]], Any] | None = None,
    worker_start: str | None = "auto",
) -> TrainResult:
    """Train ``model`` with AdamW and a cosine learning rate, resumably, on one process or many.

    Args:
        model: the network (moved to ``device``).
        dataset: a map-style dataset (:class:`~torch_arelief.train.RenderedViews`
            reads indices beyond its length as later epochs; others wrap around).
        loss_fn: ``loss_fn(model, batch) -> 0-d tensor``, the mean over the batch's items.
        steps: total optimiser steps.
        batch_size: the *global* batch, split evenly over the processes.
        lr: peak learning rate (cosine decay to 0 over ``steps``).
        out: folder for ``checkpoint.pt`` and ``log.csv`` (``None``: neither).
        config: the run's settings (JSON-like); part of the checkpoint, and a
            resume with another config is refused. The loop adds its own settings.
        seed: data and initial RNG seed.
        resume: continue from ``out/checkpoint.pt`` if it exists (else start fresh).
        checkpoint_every: steps between checkpoints (also written at the end).
        num_workers: DataLoader workers (each renders with its own GL context).
        device: where the model and batches go.
        amp: ``None`` (float32), ``"bf16"`` (bfloat16 autocast; CPU and CUDA) or
            ``"fp16"`` (CUDA, with a gradient scaler).
        weight_decay: AdamW's decoupled weight decay.
        shuffle: permute the dataset each epoch.
        progress: a tqdm bar on rank 0.
        on_step: ``on_step(step, loss)`` on every rank after every step.
        collate_fn: the DataLoader's collate function.
        worker_start: how workers start: ``"spawn"``, ``"fork"``, ``"forkserver"``;
            ``"auto"`` spawns for a rendering dataset (a worker forked from a process
            that ever made an llvmpipe context can hang, and a library cannot know
            whether its caller made one) and uses the platform default otherwise.

    Returns:
        :class:`TrainResult`.

    Raises:
        ParameterError: the world size does not divide ``batch_size``, bad settings.
        CheckpointError: ``resume=True`` and the checkpoint belongs to another config or version.
    """
    steps = check_int(steps, "steps", minimum=1)
    rank, world_size = world()
    check_global_batch(batch_size, world_size)
    lr = check_positive(lr, "lr")
    checkpoint_every = check_int(checkpoint_every, "checkpoint_every", minimum=1)
    if amp is not None and amp not in AMP_DTYPES:
        raise ParameterError(f"amp: expected None or one of {sorted(AMP_DTYPES)}, got {amp!r}")
    device = torch.device(device)
    if amp in ("fp16", "float16") and device.type != "cuda":
        raise ParameterError("amp: float16 autocast needs CUDA; use amp='bf16' on CPU")
    full_config = dict(config or {})
    full_config.update(
        steps=steps, batch_size=batch_size, lr=lr, seed=seed, amp=amp, weight_decay=weight_decay, shuffle=shuffle
    )
    out_dir = Path(out) if out is not None else None
    ckpt_path = out_dir / CHECKPOINT if out_dir is not None else None

    torch.manual_seed(item_seed_for(seed, rank))
    model = model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps, eta_min=0.0)
    scaler = torch.amp.GradScaler("cuda") if amp in ("fp16", "float16") else None
    history: list[dict[str, float]] = []
    start = 0
    if resume and ckpt_path is not None and ckpt_path.is_file():
        ck = load_checkpoint(ckpt_path, full_config)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        start = int(ck["step"])
        history = list(ck["history"])
        rngs = ck["rng"]
        _set_rng_state(rngs[rank] if rank < len(rngs) else rngs[0])
        if ck["data"]["seed"] != seed:  # pragma: no cover - the config check already covers it
            raise ParameterError("the checkpoint's data seed differs from this run's")
    resumed_from = start

    net: nn.Module = model
    if world_size > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        net = DDP(model, device_ids=[device.index] if device.type == "cuda" else None)

    ds = dataset if hasattr(dataset, "view") else _Endless(dataset)
    sampler = StepBatchSampler(
        len(ds), batch_size, steps, start_step=start, rank=rank, world_size=world_size, seed=seed, shuffle=shuffle
    )
    if worker_start == "auto":
        worker_start = "spawn" if hasattr(ds, "render") else None
    loader = torch.utils.data.DataLoader(
        ds,
        batch_sampler=sampler,
        num_workers=num_workers,
        worker_init_fn=worker_init_fn if num_workers else None,
        collate_fn=collate_fn,
        persistent_workers=False,
        multiprocessing_context=worker_start if num_workers else None,
    )

    def checkpoint(step: int) -> None:
        rngs = _gather(_rng_state(), world_size)
        if rank == 0 and ckpt_path is not None:
            save_checkpoint(
                ckpt_path,
                {
                    "step": step,
                    "model": model.state_dict(),
                    "optimizer": opt.state_dict(),
                    "scheduler": sched.state_dict(),
                    "history": history,
                    "rng": rngs,
                    "data": {**sampler.state_dict(), "next_step": step},
                },
                full_config,
            )
            _write_log(out_dir / LOG, history)  # type: ignore[operator]
        if world_size > 1:
            import torch.distributed as dist

            dist.barrier()

    bar = None
    if progress and rank == 0:
        try:
            from tqdm.auto import tqdm

            bar = tqdm(total=steps, initial=start, desc="train", leave=False)
        except ImportError:  # pragma: no cover
            bar = None
    amp_dtype = AMP_DTYPES.get(amp) if amp else None
    step = start
    net.train()
    for batch in loader:
        batch = _to(batch, device)
        opt.zero_grad(set_to_none=True)
        with torch.autocast(device.type, dtype=amp_dtype or torch.bfloat16, enabled=amp_dtype is not None):
            loss = loss_fn(net, batch)
        if loss.dim() != 0:
            raise ParameterError(f"loss_fn: expected a 0-d loss, got shape {tuple(loss.shape)}")
        if scaler is not None:
            scaler.scale(loss).backward()
            scaler.step(opt)
            scaler.update()
        else:
            loss.backward()
            opt.step()
        value = loss.detach().float()
        if world_size > 1:
            import torch.distributed as dist

            dist.all_reduce(value)
            value = value / world_size
        history.append({"step": step, "loss": float(value), "lr": float(opt.param_groups[0]["lr"])})
        sched.step()
        step += 1
        if not math.isfinite(float(value)):
            raise ParameterError(f"the loss became {float(value)} at step {step - 1}; lower lr or check the data")
        if on_step is not None:
            on_step(step, float(value))
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{float(value):.4g}")
        if step % checkpoint_every == 0 and step < steps:
            checkpoint(step)
    if bar is not None:
        bar.close()
    if step > resumed_from or (ckpt_path is not None and not ckpt_path.is_file()):
        checkpoint(step)
    return TrainResult(model=model, history=history, step=step, resumed_from=resumed_from)


def item_seed_for(seed: int, rank: int) -> int:

    return item_seed(seed, rank, 0x7A11)


def _to(batch: Any, device: torch.device) -> Any:
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, dict):
        return {k: _to(v, device) for k, v in batch.items()}
    if isinstance(batch, (list, tuple)):
        return type(batch)(_to(v, device) for v in batch)
    return batch
