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
with a record whose files exist and whose mesh file has the SHA-256 recorded
(a replaced mesh is rendered again), and redoes the others; ``retry_failed``
redoes the failed ones too.

The index cannot lose work: ``batch.json`` records the run's inputs, and a run
into an existing OUT with another set of meshes is refused unless
``extend=True`` adds them (the manifest then lists the old and the new); a lock
(``batch.lock``, ``flock``) stops a second run into the same OUT while one is
running, and records that do not parse as ours (hand-edited, another version)
are counted, reported and rendered again, never trusted.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..atomic import atomic_write, clean_temporaries
from ..checks import require
from ..errors import ParameterError
from .config import BatchConfig
from .inputs import MeshTask, discover_meshes
from .worker import init_worker, render_task

__all__ = ["run_batch", "BatchSummary", "MANIFEST", "SETTINGS", "LOCK", "default_workers", "file_sha256"]

MANIFEST = "manifest.jsonl"
SETTINGS = "batch.json"
RECORDS = "records"
#: The lock a run holds on OUT (``flock``: released by the kernel when the run dies, SIGKILL included).
LOCK = "batch.lock"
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
    malformed: int = 0
    changed: int = 0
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
        if self.changed:
            fail += f", {n(self.changed, 'mesh')} changed since rendered (rendered again)"
        if self.malformed:
            fail += f", {self.malformed} malformed record{'' if self.malformed == 1 else 's'} skipped (rendered again)"
        return (
            f"batch: {n(self.rendered_items, 'item')} rendered ({n(self.rendered_meshes, 'mesh')}, "
            f"{n(self.images, 'image')}), "
            f"{self.skipped_items} already done, {fail}; {self.seconds:.1f} s, "
            f"{self.items_per_second:.2f} items/s, {self.backend} x{self.workers} -> {self.manifest}"
        )


# ---------------------------------------------------------------------------- files
def _check_writable(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        with atomic_write(out / ".write-probe") as tmp:
            tmp.write_bytes(b"ok")
        (out / ".write-probe").unlink()
    except OSError as exc:
        raise ParameterError(f"-o {out}: the output folder cannot be written ({exc.strerror or exc})") from None


def _write_bytes(path: Path, data: bytes) -> None:
    with atomic_write(path) as tmp:
        tmp.write_bytes(data)


def _write_json(path: Path, obj: Any) -> None:
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n", encoding="utf-8")


#: Deepest JSON nesting a record may have (records are a few levels deep).
_MAX_RECORD_DEPTH = 16
_TIMING_KEYS = ("load_s", "curvature_s", "curvature_cached", "raster_s", "shade_s", "encode_s", "total_s")


def _depth(obj: Any, limit: int) -> bool:
    """Whether ``obj`` nests at most ``limit`` levels (iterative: no recursion on hostile input)."""
    stack = [(obj, 0)]
    while stack:
        o, d = stack.pop()
        if d > limit:
            return False
        if isinstance(o, dict):
            stack.extend((v, d + 1) for v in o.values())
        elif isinstance(o, list):
            stack.extend((v, d + 1) for v in o)
    return True


def _inside(out: Path, rel: Any) -> bool:
    """Whether ``rel`` is a relative path that stays inside ``out``."""
    if not isinstance(rel, str) or not rel or os.path.isabs(rel) or "\0" in rel:
        return False
    parts = Path(rel).parts
    return ".." not in parts


def _valid_record(rec: Any, out: Path) -> bool:
    """Whether ``rec`` has the shape this version writes (every field the resume and manifest read)."""
    if not isinstance(rec, dict) or rec.get("schema") != SCHEMA or not isinstance(rec.get("id"), str):
        return False
    mesh = rec.get("mesh")
    if not isinstance(mesh, dict) or not isinstance(mesh.get("path"), str):
        return False
    if rec.get("status") == "failed":
        err = rec.get("error")
        return isinstance(err, dict) and isinstance(err.get("type"), str) and isinstance(err.get("message"), str)
    if rec.get("status") != "ok":
        return False
    items, t = rec.get("items"), rec.get("timings")
    if not isinstance(items, list) or not items or not isinstance(t, dict) or "version" not in rec:
        return False
    if not all(k in t for k in _TIMING_KEYS) or not isinstance(t["shade_s"], dict):
        return False
    for item in items:
        if not isinstance(item, dict):
            return False
        view, images, gb = item.get("view"), item.get("images"), item.get("gbuffer")
        if isinstance(view, bool) or not isinstance(view, int) or not 0 <= view < 10**6:
            return False
        if not isinstance(images, dict) or not all(_inside(out, v) for v in images.values()):
            return False
        if gb is not None and not _inside(out, gb):
            return False
    return True


def _read_record(path: Path, out: Path) -> dict[str, Any] | None | bool:
    """A finished mesh's record; None when absent or its files are missing; False when malformed."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return False
    try:
        rec = json.loads(text)
    except (ValueError, RecursionError):
        return False
    if not _depth(rec, _MAX_RECORD_DEPTH) or not _valid_record(rec, out):
        return False
    if rec["status"] == "ok":
        for item in rec["items"]:
            names = list(item["images"].values()) + ([item["gbuffer"]] if item.get("gbuffer") else [])
            if not all((out / n).is_file() for n in names):
                return None
    return rec


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The SHA-256 of a file's bytes (read in 1 MiB blocks): what a resume compares."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@contextlib.contextmanager
def _run_lock(out: Path) -> Iterator[None]:
    """Hold ``OUT/batch.lock`` for the run; a second run into OUT is refused while it is held."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "?"
            raise ParameterError(
                f"-o {out}: another batch (pid {holder}) is writing into this folder; wait for it to end "
                "or use another -o"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)  # the kernel releases the lock (also when the process is killed)


def _planned_inputs(out: Path, tasks: Sequence[MeshTask], extend: bool, overwrite: bool) -> list[dict[str, str]]:
    """The inputs ``batch.json`` records after this run; refuses another set of meshes unless extending."""
    now = [{"path": t.path, "id": t.id} for t in tasks]
    if overwrite:
        return now
    old: list[dict[str, str]] | None = None
    try:
        saved = json.loads((out / SETTINGS).read_text(encoding="utf-8"))
        got = saved.get("inputs") if isinstance(saved, dict) else None
        if isinstance(got, list) and all(
            isinstance(e, dict) and isinstance(e.get("path"), str) and isinstance(e.get("id"), str) for e in got
        ):
            old = [{"path": e["path"], "id": e["id"]} for e in got]
    except (OSError, ValueError, RecursionError):
        pass
    if old is None:  # a batch of an earlier version: its inputs are those its records name
        old = []
        for p in sorted((out / RECORDS).glob("*.json")) if (out / RECORDS).is_dir() else []:
            rec = _read_record(p, out)
            if isinstance(rec, dict):
                old.append({"path": rec["mesh"]["path"], "id": rec["id"]})
    if not old:
        return now
    have = {e["path"] for e in old}
    given = {e["path"] for e in now}
    if have == given:
        return old
    added, missing = sorted(given - have), sorted(have - given)
    if extend:
        return old + [e for e in now if e["path"] not in have]
    what = []
    if added:
        what.append(f"{len(added)} mesh{'es' if len(added) > 1 else ''} it does not hold (e.g. {added[0]})")
    if missing:
        what.append(f"not {len(missing)} of its mesh{'es' if len(missing) > 1 else ''} (e.g. {missing[0]})")
    raise ParameterError(
        f"-o {out}: the folder holds a batch of other inputs: these inputs name {' and '.join(what)}; "
        "pass --extend to add them to it, --overwrite to start again, or use another -o"
    )


def _manifest_lines(records: Iterable[dict[str, Any]]) -> Iterator[str]:
    """One JSON line per item (mesh, view), then one per failed mesh."""
    failures = []
    for rec in records:
        if rec["status"] != "ok":
            failures.append(rec)
            continue
        for item in rec["items"]:
            line = {
                "kind": "item",
                "schema": SCHEMA,
                "id": f"{rec['id']}/v{item['view']:03d}",
                "mesh": rec["mesh"],
                **item,
                "timings": _item_timings(rec, item),
                "version": rec["version"],
                "worker": rec.get("worker"),
            }
            yield json.dumps(line, sort_keys=True)
    for rec in failures:
        yield json.dumps(
            {
                "kind": "failure",
                "schema": SCHEMA,
                "id": rec["id"],
                "mesh": rec["mesh"],
                "error": {k: v for k, v in rec["error"].items() if k != "traceback"},
                "version": rec.get("version"),
            },
            sort_keys=True,
        )


def _item_timings(rec: dict[str, Any], item: dict[str, Any]) -> dict[str, Any]:
    """The mesh's timings shared out per item (load, curvature, rasterisation are per mesh)."""
    t = rec["timings"]
    n = max(1, int(t.get("views", 1)))
    return {
        "mesh_load_s": t["load_s"],
        "mesh_curvature_s": t["curvature_s"],
        "curvature_cached": t["curvature_cached"],
        "raster_s": round(t["raster_s"] / n, 6),
        "shade_s": {s: round(x / n, 6) for s, x in t["shade_s"].items()},
        "encode_s": round(t["encode_s"] / n, 6),
        "mesh_total_s": t["total_s"],
        "mesh_views": n,
    }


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

            self.bar = tqdm(
                total=total, initial=initial, unit="item", file=stream, dynamic_ncols=True, desc="batch", smoothing=0.1
            )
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
        print(
            f"batch: {self.done}/{self.total} items, failed meshes: {self.failed}, {rate:.2f} items/s, ETA {eta:.0f} s",
            file=self.stream,
            flush=True,
        )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ------------------------------------------------------------------------ backends
def _local_results(cfg: BatchConfig, tasks: Sequence[MeshTask], workers: int) -> Iterator[dict[str, Any]]:
    """Results of a spawn-context process pool, as they finish (a crashed worker fails its mesh only)."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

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
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=init_worker, initargs=(cfg.threads, os.getpid())
    )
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
                pool = ProcessPoolExecutor(
                    max_workers=workers, mp_context=ctx, initializer=init_worker, initargs=(cfg.threads, os.getpid())
                )
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _crash(task: MeshTask, exc: BaseException) -> dict[str, Any]:
    return {
        "status": "failed",
        "id": task.id,
        "mesh": {"path": task.path},
        "error": {"type": "WorkerCrashed", "message": f"{type(exc).__name__}: {exc}", "stage": "worker"},
        "timings": {},
    }


def _ray_results(
    cfg: BatchConfig, tasks: Sequence[MeshTask], workers: int | None, address: str | None, used: dict[str, int]
) -> Iterator[dict[str, Any]]:
    """Results of Ray tasks (one CPU each), at most ``workers`` in flight."""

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
            "resume with the same arguments, or pass --overwrite to redo everything"
        )


def run_batch(
    inputs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    config: BatchConfig | None = None,
    *,
    workers: int | None = None,
    ray: bool = False,
    ray_address: str | None = None,
    overwrite: bool = False,
    extend: bool = False,
    retry_failed: bool = False,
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
        extend: add these inputs to the batch already in ``out`` (without it, a
            run whose meshes differ from those ``out`` holds is refused).
        retry_failed: render the meshes that failed last time again (a mesh whose
            file changed is rendered again anyway).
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
            without meshes, an unwritable ``out``, bad settings, ``out``
            holding a batch made with other settings or other inputs (without
            ``extend``), or another run writing into ``out``.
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
        require("ray", "ray", "arelief batch --ray")
    tasks = discover_meshes(inputs, exclude=out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"-o {out}: exists and is not a folder")
    _check_writable(out)
    with _run_lock(out):
        return _run_locked(
            cfg,
            tasks,
            out,
            workers=workers,
            ray=ray,
            ray_address=ray_address,
            overwrite=overwrite,
            extend=extend,
            retry_failed=retry_failed,
            progress=progress,
            stream=stream,
            manifest_every=manifest_every,
            on_result=on_result,
            t_start=t_start,
        )


def _run_locked(
    cfg: BatchConfig,
    tasks: Sequence[MeshTask],
    out: Path,
    *,
    workers: int | None,
    ray: bool,
    ray_address: str | None,
    overwrite: bool,
    extend: bool,
    retry_failed: bool,
    progress: str,
    stream: Any,
    manifest_every: float,
    on_result: Callable[[dict[str, Any]], None] | None,
    t_start: float,
) -> BatchSummary:
    settings = cfg.settings()
    _check_settings(out, settings, overwrite)
    inputs = _planned_inputs(out, tasks, extend, overwrite)
    stream = sys.stderr if stream is None else stream

    if overwrite:
        for name in OWNED:
            shutil.rmtree(out / name, ignore_errors=True)
        (out / MANIFEST).unlink(missing_ok=True)
    clean_temporaries(out)

    _write_json(out / SETTINGS, {"schema": SCHEMA, "version": __version__, "settings": settings, "inputs": inputs})

    n_views = len(cfg.cameras) if cfg.cameras is not None else cfg.views
    records: dict[str, dict[str, Any]] = {}
    hashes: dict[str, str] = {}
    malformed = changed = 0
    for t in tasks:
        try:
            hashes[t.id] = file_sha256(t.path)
        except OSError:
            hashes[t.id] = ""  # unreadable now: the worker says why
        rec = _read_record(out / RECORDS / f"{t.id}.json", out)
        if rec is False:
            malformed += 1
            continue
        if rec is None or rec["mesh"]["path"] != t.path:
            continue
        stored = rec["mesh"].get("file_sha256")
        if stored is not None and stored != hashes[t.id]:
            changed += 1  # the mesh file was replaced since: its images are stale
            continue
        if retry_failed and rec["status"] != "ok":
            continue
        records[t.id] = rec
    # Meshes of an extended batch that this run was not given stay in the manifest.
    given = {t.id for t in tasks}
    kept = [e for e in inputs if e["id"] not in given]
    for e in kept:
        rec = _read_record(out / RECORDS / f"{e['id']}.json", out)
        if isinstance(rec, dict):
            records[e["id"]] = rec
    listed = [e["id"] for e in inputs]
    pending = [t for t in tasks if t.id not in records]
    summary = BatchSummary(
        meshes=len(tasks),
        items_total=len(tasks) * n_views,
        malformed=malformed,
        changed=changed,
        skipped_meshes=len(records),
        skipped_items=sum(len(r.get("items", [])) for r in records.values()),
        backend="ray" if ray else "local",
        workers=workers or (0 if ray else default_workers()),
        manifest=str(out / MANIFEST),
    )
    summary.failed = [records[t.id] for t in tasks if t.id in records and records[t.id]["status"] != "ok"]
    summary.skipped_meshes = sum(1 for t in tasks if t.id in records)
    summary.skipped_items = sum(len(records[t.id].get("items", [])) for t in tasks if t.id in records)
    n_workers = workers or (None if ray else default_workers())

    def write_manifest() -> None:
        lines = list(_manifest_lines(records[i] for i in listed if i in records))
        with atomic_write(out / MANIFEST) as tmp:
            tmp.write_text("".join(line + "\n" for line in lines), encoding="utf-8")

    bar = _Progress(
        summary.items_total,
        summary.skipped_items + len(summary.failed) * n_views,
        "none" if progress == "none" else progress,
        stream,
    )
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
                if isinstance(res.get("mesh"), dict):
                    res["mesh"]["file_sha256"] = hashes.get(res["id"], "")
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
