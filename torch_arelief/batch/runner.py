"""The driver of a batch: plan, resume, dispatch (process pool or Ray tasks), write, report.

Only the driver writes, and always through :func:`~torch_arelief.atomic.atomic_write`:

1. a worker returns a mesh's encoded files; the driver writes each one
   (temporary file, fsync, rename);
2. then the mesh's record, ``records/<id>.json`` (again atomically): a record
   exists only once all the files it names do;
3. ``manifest.jsonl`` is rebuilt from the records in memory (atomically) every
   ``manifest_every`` seconds and at the end.

So a run killed at any moment (SIGKILL included) leaves finished meshes with
their records, at most some files of an unfinished mesh (named as a rerun
names them, so they are replaced, never duplicated) and temporaries (removed
on the next start); the manifest on disk is always a consistent, complete
description of the records it was built from. The rerun skips every mesh
with a record whose files exist and redoes the others.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from ..atomic import atomic_write, clean_temporaries
from ..errors import ParameterError
from .config import BatchConfig
from .inputs import MeshTask, discover_meshes

__all__ = ["run_batch", "BatchSummary", "MANIFEST", "SETTINGS", "default_workers"]

MANIFEST = "manifest.jsonl"
SETTINGS = "batch.json"
RECORDS = "records"
#: Folders the batch owns inside OUT (``--overwrite`` empties exactly these).
OWNED = ("images", "gbuffers", RECORDS)
#: Version of the record / manifest layout (bumped on incompatible changes).
SCHEMA = 1
_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class BatchSummary:
    """What a run did. ``items`` are (mesh, view) pairs; ``images`` one per item and style."""

    meshes: int = 0
    items_total: int = 0
    rendered_meshes: int = 0
    rendered_items: int = 0
    skipped_meshes: int = 0
    skipped_items: int = 0
    failed: list[dict[str, Any]] = field(default_factory=list)
    images: int = 0
    seconds: float = 0.0
    backend: str = "local"
    workers: int = 1
    manifest: str = ""

    @property
    def items_per_second(self) -> float:
        return self.rendered_items / self.seconds if self.seconds > 0 else 0.0

    def line(self) -> str:
        """The one-line summary the command prints."""
        def n(k: int, word: str) -> str:
            return f"{k} {word}{'' if k == 1 else 'es' if word.endswith('h') else 's'}"

        fail = f"{n(len(self.failed), 'mesh')} failed"
        return (f"batch: {n(self.rendered_items, 'item')} rendered ({n(self.rendered_meshes, 'mesh')}, "
                f"{n(self.images, 'image')}), "
                f"{self.skipped_items} already done, {fail}; {self.seconds:.1f} s, "
                f"{self.items_per_second:.2f} items/s, {self.backend} x{self.workers} -> {self.manifest}")


# ---------------------------------------------------------------------------- files
def _check_writable(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        with atomic_write(out / ".write-probe") as tmp:
            tmp.write_bytes(b"ok")
        (out / ".write-probe").unlink()
    except OSError as exc:
        raise ParameterError(f"-o {out}: the output folder cannot be written "
                             f"({exc.strerror or exc})") from None


def _write_bytes(path: Path, data: bytes) -> None:
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)


def _write_json(path: Path, obj: Any) -> None:
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n", encoding="utf-8")


def _read_record(path: Path, out: Path) -> dict[str, Any] | None:
    """A finished mesh's record, or None when it is absent, foreign or its files are missing."""
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("schema") != SCHEMA:
        return None
    if rec.get("status") == "ok":
        for item in rec.get("items", []):
            names = list(item.get("images", {}).values()) + ([item["gbuffer"]] if item.get("gbuffer") else [])
            if not all((out / n).is_file() for n in names):
                return None
    return rec


def _manifest_lines(records: Iterable[dict[str, Any]]) -> Iterator[str]:
    """One JSON line per item (mesh, view), then one per failed mesh."""
    failures = []
    for rec in records:
        if rec["status"] != "ok":
            failures.append(rec)
            continue
        for item in rec["items"]:
            line = {"kind": "item", "schema": SCHEMA, "id": f"{rec['id']}/v{item['view']:03d}",
                    "mesh": rec["mesh"], **item, "timings": _item_timings(rec, item),
                    "version": rec["version"], "worker": rec.get("worker")}
            yield json.dumps(line, sort_keys=True)
    for rec in failures:
        yield json.dumps({"kind": "failure", "schema": SCHEMA, "id": rec["id"], "mesh": rec["mesh"],
                          "error": {k: v for k, v in rec["error"].items() if k != "traceback"},
                          "version": rec.get("version")}, sort_keys=True)


def _item_timings(rec: dict[str, Any], item: dict[str, Any]) -> dict[str, Any]:
    """The mesh's timings shared out per item (load, curvature, rasterisation are per mesh)."""
    t = rec["timings"]
    n = max(1, int(t.get("views", 1)))
    return {"mesh_load_s": t["load_s"], "mesh_curvature_s": t["curvature_s"],
            "curvature_cached": t["curvature_cached"], "raster_s": round(t["raster_s"] / n, 6),
            "shade_s": {s: round(x / n, 6) for s, x in t["shade_s"].items()},
            "encode_s": round(t["encode_s"] / n, 6), "mesh_total_s": t["total_s"], "mesh_views": n}


# ----------------------------------------------------------------------- progress
class _Progress:
    """tqdm on a terminal; plain, rate-limited log lines otherwise (CI, files)."""

    def __init__(self, total: int, initial: int, mode: str, stream: Any) -> None:
        self.total, self.done, self.failed = total, initial, 0
        self.stream = stream
        self.t0 = time.perf_counter()
        self.start = initial
        self.last_log = 0.0
        if mode == "auto":
            mode = "bar" if getattr(stream, "isatty", lambda: False)() else "log"
        self.mode = mode
        self.bar = None
        if mode == "bar":
            try:
                from tqdm import tqdm
            except ImportError:  # the optional 'batch' extra: fall back to log lines
                self.mode = "log"
                return

            self.bar = tqdm(total=total, initial=initial, unit="item", file=stream, dynamic_ncols=True,
                            desc="batch", smoothing=0.1)
            self.bar.set_postfix(failed=0)

    def update(self, items: int, failed: bool) -> None:
        self.done += items
        self.failed += int(failed)
        if self.bar is not None:
            self.bar.update(items)
            self.bar.set_postfix(failed=self.failed)
            return
        if self.mode != "log":
            return
        now = time.perf_counter()
        if now - self.last_log < 5.0 and self.done < self.total:
            return
        self.last_log = now
        el = now - self.t0
        rate = (self.done - self.start) / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        print(f"batch: {self.done}/{self.total} items, failed meshes: {self.failed}, {rate:.2f} items/s, "
              f"ETA {eta:.0f} s", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ------------------------------------------------------------------------ backends
def _local_results(cfg: BatchConfig, tasks: Sequence[MeshTask], workers: int) -> Iterator[dict[str, Any]]:
    """Results of a spawn-context process pool, as they finish (a crashed worker fails its mesh only)."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    from .worker import init_worker, render_task

    # 'spawn', never 'fork': a child forked from a process holding a GL context
    # (a notebook that rendered, a test) hangs in the driver.
    ctx = multiprocessing.get_context("spawn")
    # Native thread pools (OpenMP, OpenBLAS, MKL) size themselves when the worker imports
    # numpy/torch, before any initializer runs: set them through the environment the
    # spawned workers inherit, to the worker's thread count, as Ray does for its tasks.
    saved = {k: os.environ.get(k) for k in _THREAD_ENV}
    for k in _THREAD_ENV:
        os.environ.setdefault(k, str(cfg.threads))
    queue = list(tasks)[::-1]
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker,
                               initargs=(cfg.threads, os.getpid()))
    running: dict[Any, MeshTask] = {}
    try:
        while queue or running:
            while queue and len(running) < 2 * workers:  # bounded: results hold encoded files
                t = queue.pop()
                running[pool.submit(render_task, cfg, t)] = t
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                t = running.pop(fut)
                try:
                    yield fut.result()
                except BrokenProcessPool as exc:
                    broken = True
                    yield _crash(t, exc)
                except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable result
                    yield _crash(t, exc)
            if broken:  # every in-flight mesh of the dead pool is lost; start a new pool
                for fut, t in list(running.items()):
                    yield _crash(t, RuntimeError("the worker pool broke while this mesh was rendering"))
                running.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker,
                                           initargs=(cfg.threads, os.getpid()))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _crash(task: MeshTask, exc: BaseException) -> dict[str, Any]:
    return {"status": "failed", "id": task.id, "mesh": {"path": task.path},
            "error": {"type": "WorkerCrashed", "message": f"{type(exc).__name__}: {exc}", "stage": "worker"},
            "timings": {}}


def _ray_results(cfg: BatchConfig, tasks: Sequence[MeshTask], workers: int | None,
                 address: str | None, used: dict[str, int]) -> Iterator[dict[str, Any]]:
    """Results of Ray tasks (one CPU each), at most ``workers`` in flight."""
    from ..checks import require

    ray = require("ray", "ray", "arelief batch --ray")
    started = False
    if not ray.is_initialized():
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kw["address"] = address
        elif workers:
            kw["num_cpus"] = workers
        ray.init(**kw)
        started = True
    try:
        from .worker import render_task

        remote = ray.remote(num_cpus=1, max_retries=1)(render_task)
        if not workers:
            workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        used["workers"] = workers
        cfg_ref = ray.put(cfg)
        queue = list(tasks)[::-1]
        running: dict[Any, MeshTask] = {}
        while queue or running:
            while queue and len(running) < workers:
                t = queue.pop()
                running[remote.remote(cfg_ref, t)] = t
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                t = running.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a dead worker or node fails its mesh only
                    yield _crash(t, exc)
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------- run
def _check_settings(out: Path, settings: dict[str, Any], overwrite: bool) -> None:
    path = out / SETTINGS
    if overwrite or not path.is_file():
        return
    try:
        old = json.loads(path.read_text(encoding="utf-8")).get("settings")
    except (OSError, ValueError, AttributeError):
        old = None
    if old is None:
        raise ParameterError(f"-o {out}: {SETTINGS} is unreadable; pass --overwrite to start again")
    if old != settings:
        diff = sorted(k for k in set(old) | set(settings) if old.get(k) != settings.get(k))
        raise ParameterError(
            f"-o {out}: the folder holds a batch made with other settings ({', '.join(diff)} differ); "
            "resume with the same arguments, or pass --overwrite to redo everything")


def run_batch(
    inputs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    config: BatchConfig | None = None,
    *,
    workers: int | None = None,
    ray: bool = False,
    ray_address: str | None = None,
    overwrite: bool = False,
    progress: str = "auto",
    stream: Any = None,
    manifest_every: float = 30.0,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> BatchSummary:
    """Render every (mesh, view, style) of ``inputs`` into ``out``; resumable.

    Args:
        inputs: mesh files, folders, text files of paths (see :func:`discover_meshes`).
        out: the output folder (layout in the README, "Batch rendering").
        config: what to render (:class:`BatchConfig`, validated here).
        workers: processes (local) or tasks in flight (Ray); default: the
            cores here (local), the cluster's CPUs (Ray).
        ray: run the meshes as Ray tasks; ``ray_address`` joins a cluster
            (default: the running Ray, else a new local one).
        overwrite: redo everything (empties the batch's own folders first).
        progress: ``"auto"`` (tqdm on a terminal, log lines otherwise),
            ``"bar"``, ``"log"`` or ``"none"``.
        stream: where progress goes (default ``sys.stderr``).
        manifest_every: seconds between manifest rebuilds during the run.
        on_result: called with each mesh's record once it is written.

    Returns:
        A :class:`BatchSummary`.

    The local pool starts its workers with ``spawn``: a script that calls this
    must guard its entry point with ``if __name__ == "__main__":`` (as for any
    spawn-based ``multiprocessing``).

    Raises:
        ParameterError: (before any work) no inputs, missing paths, a folder
            without meshes, an unwritable ``out``, bad settings, or ``out``
            holding a batch made with other settings.
        MissingDependencyError: ``ray=True`` without Ray installed.
    """
    t_start = time.perf_counter()
    cfg = (config or BatchConfig()).validate()
    out = Path(out)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ParameterError(f"--workers: expected an int >= 1, got {workers!r}")
    if progress not in ("auto", "bar", "log", "none"):
        raise ParameterError(f"progress: expected auto, bar, log or none, got {progress!r}")
    if ray:
        from ..checks import require

        require("ray", "ray", "arelief batch --ray")
    tasks = discover_meshes(inputs, exclude=out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"-o {out}: exists and is not a folder")
    _check_writable(out)
    settings = cfg.settings()
    _check_settings(out, settings, overwrite)
    stream = sys.stderr if stream is None else stream

    if overwrite:
        for name in OWNED:
            shutil.rmtree(out / name, ignore_errors=True)
        (out / MANIFEST).unlink(missing_ok=True)
    clean_temporaries(out)
    from .. import __version__

    _write_json(out / SETTINGS, {"schema": SCHEMA, "version": __version__, "settings": settings})

    n_views = len(cfg.cameras) if cfg.cameras is not None else cfg.views
    records: dict[str, dict[str, Any]] = {}
    for t in tasks:
        rec = _read_record(out / RECORDS / f"{t.id}.json", out)
        if rec is not None and rec.get("mesh", {}).get("path") == t.path:
            records[t.id] = rec
    pending = [t for t in tasks if t.id not in records]
    summary = BatchSummary(meshes=len(tasks), items_total=len(tasks) * n_views,
                           skipped_meshes=len(records),
                           skipped_items=sum(len(r.get("items", [])) for r in records.values()),
                           backend="ray" if ray else "local",
                           workers=workers or (0 if ray else default_workers()),
                           manifest=str(out / MANIFEST))
    summary.failed = [r for r in records.values() if r["status"] != "ok"]
    n_workers = workers or (None if ray else default_workers())

    def write_manifest() -> None:
        lines = list(_manifest_lines(records[t.id] for t in tasks if t.id in records))
        with atomic_write(out / MANIFEST) as tmp:
            tmp.write_text("".join(line + "\n" for line in lines), encoding="utf-8")

    bar = _Progress(summary.items_total, summary.skipped_items + len(summary.failed) * n_views,
                    "none" if progress == "none" else progress, stream)
    last_manifest = time.perf_counter()
    used: dict[str, int] = {}
    try:
        if pending:
            if ray:
                results = _ray_results(cfg, pending, n_workers, ray_address, used)
            else:
                results = _local_results(cfg, pending, min(n_workers or 1, len(pending)))
            for res in results:
                files = res.pop("files", {})
                for rel, data in files.items():
                    _write_bytes(out / rel, data)
                res["schema"] = SCHEMA
                _write_json(out / RECORDS / f"{res['id']}.json", res)
                records[res["id"]] = res
                ok = res["status"] == "ok"
                if ok:
                    summary.rendered_meshes += 1
                    summary.rendered_items += len(res["items"])
                    summary.images += sum(len(i["images"]) for i in res["items"])
                else:
                    summary.failed.append(res)
                bar.update(n_views, not ok)
                if on_result is not None:
                    on_result(res)
                if time.perf_counter() - last_manifest > manifest_every:
                    write_manifest()
                    last_manifest = time.perf_counter()
    finally:
        bar.close()
        write_manifest()
    summary.seconds = time.perf_counter() - t_start
    if ray and not summary.workers:
        summary.workers = used.get("workers", 0)
    return summary
