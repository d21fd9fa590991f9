"""Which meshes a batch renders: files, folders searched for mesh formats, text files of paths."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..checks import require
from ..errors import ParameterError
from ..geometry.mesh import ARCHIVE_SUFFIXES

__all__ = ["MeshTask", "mesh_extensions", "discover_meshes", "LIST_SUFFIXES"]

#: A file with one of these suffixes is read as a list of paths, one a line ('#' starts a comment).
LIST_SUFFIXES = (".txt", ".lst", ".list")
# Formats trimesh reads that never hold triangles: a folder search skips them
# (given explicitly, load_mesh still says why such a file is not a mesh).
_NOT_MESHES = {"xyz", "dxf", "stl_ascii"}


def mesh_extensions() -> tuple[str, ...]:
    """The file name endings a folder search picks up: every triangle format ``load_mesh`` reads."""

    trimesh = require("trimesh", "mesh", "arelief batch")
    # Archives (zip, bz2, tar.gz) are refused by load_mesh: their unpacked size is unbounded.
    formats = {e for e in trimesh.available_formats() if not ("." + e).endswith(ARCHIVE_SUFFIXES)}
    return tuple(sorted(formats - _NOT_MESHES, key=len, reverse=True))


@dataclass(frozen=True)
class MeshTask:
    """One mesh of the batch: ``path`` (absolute) and ``id``, the name of its output folder.

    ``id`` is the file's stem plus 8 hex digits of its absolute path, so two
    ``bunny.obj`` in different folders never share outputs, and it is known
    before the mesh is loaded (resuming needs no loading).
    """

    path: str
    id: str
    index: int


def _task_id(path: Path) -> str:
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", path.name.split(".")[0]) or "mesh"
    return f"{stem[:48]}-{hashlib.sha1(str(path).encode()).hexdigest()[:8]}"


def _matches(name: str, exts: Sequence[str]) -> bool:
    low = name.lower()
    return any(low.endswith("." + e) for e in exts)


def _search(folder: Path, exts: Sequence[str], exclude: Path | None) -> list[Path]:
    found = []
    for p in sorted(folder.rglob("*")):
        if exclude is not None and (p == exclude or exclude in p.parents):
            continue  # never pick up our own outputs when OUT lies inside an input folder
        if any(part.startswith(".") for part in p.relative_to(folder).parts):
            continue  # hidden files, temporaries of killed writers
        if p.is_file() and _matches(p.name, exts):
            found.append(p)
    if not found:
        raise ParameterError(
            f"{folder}: the folder holds no mesh files (searched for {', '.join('.' + e for e in sorted(exts))})"
        )
    return found


def _read_list(path: Path) -> list[Path]:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{path}: cannot read the list of paths ({exc})") from None
    entries = [line.split("#", 1)[0].strip() for line in lines]
    out = [(path.parent / e) if not Path(e).is_absolute() else Path(e) for e in entries if e]
    if not out:
        raise ParameterError(f"{path}: the list of paths is empty (expected one mesh file or folder a line)")
    return out


def discover_meshes(inputs: Iterable[str | Path], *, exclude: str | Path | None = None) -> list[MeshTask]:
    """The meshes named by ``inputs``, in a stable order, each once.

    Args:
        inputs: mesh files (kept even if they turn out broken: the batch
            records their error), folders (searched recursively for
            :func:`mesh_extensions`, hidden entries skipped), and text files
            (``.txt``, ``.lst``, ``.list``) listing such paths, one a line,
            relative to the list's folder.
        exclude: a folder never searched (the batch's output folder).

    Returns:
        :class:`MeshTask` per mesh, in input order (folders sorted by path).

    Raises:
        ParameterError: no inputs, a path that does not exist, a folder with
            no mesh files, an empty or unreadable list, a file that is neither
            a mesh format nor a list.
    """
    items = [Path(p) for p in inputs]
    if not items:
        raise ParameterError("INPUT: expected at least one mesh file, folder or text file of paths, got none")
    exts = mesh_extensions()
    ex = Path(exclude).resolve() if exclude is not None else None
    found: list[Path] = []

    def add(p: Path, from_list: Path | None) -> None:
        where = f" (listed in {from_list})" if from_list else ""
        if p.is_dir():
            found.extend(_search(p, exts, ex))
        elif p.is_file():
            if _matches(p.name, exts) or from_list is not None:
                found.append(p)
            elif p.suffix.lower() in LIST_SUFFIXES:
                for q in _read_list(p):
                    add(q, p)
            else:
                raise ParameterError(
                    f"{p}: not a mesh file (expected one of {', '.join('.' + e for e in sorted(exts))}), "
                    f"a folder, or a list of paths ({', '.join(LIST_SUFFIXES)})"
                )
        else:
            raise ParameterError(f"{p}{where}: no such file or folder")

    for p in items:
        add(p, None)
    seen: set[Path] = set()
    tasks = []
    for p in found:
        r = p.resolve()
        if r in seen:
            continue
        seen.add(r)
        tasks.append(MeshTask(path=str(r), id=_task_id(r), index=len(tasks)))
    return tasks
