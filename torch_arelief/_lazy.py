"""Public names that load on first use: one helper for every package's ``__init__``.

``import torch_arelief`` (or ``torch_arelief.render``, ...) stays cheap: optional heavy
back-ends (moderngl, onnxruntime, numba, Ray) load only when a name that needs them is used.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_attributes"]


def lazy_attributes(
    package: str, table: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``: ``table`` maps a public name to the submodule
    (relative to ``package``) that defines it; a loaded name is kept in ``namespace`` (the
    package's ``globals()``), so each one is imported once."""

    def __getattr__(name: str) -> Any:
        mod = table.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{mod}", package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return list(namespace.get("__all__", sorted(table)))

    return __getattr__, __dir__
