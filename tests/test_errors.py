"""Every error class lives in torch_arelief.errors, is exported lazily, and stays importable where it was."""

from __future__ import annotations

import ast
from pathlib import Path

import torch_arelief
from torch_arelief import errors

PACKAGE = Path(torch_arelief.__file__).parent


def test_every_error_class_is_defined_in_errors():
    outside = []
    for path in PACKAGE.rglob("*.py"):
        if path.name == "errors.py" and path.parent == PACKAGE:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                bases = [ast.unparse(b) for b in node.bases]
                if node.name.endswith("Error") or any(b.endswith("Error") for b in bases):
                    outside.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.name}")
    assert outside == []


def test_every_error_is_in_the_lazy_table_and_derives_from_the_family():
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert getattr(torch_arelief, name) is cls
        assert issubclass(cls, errors.AReliefError)


def test_moved_errors_stay_importable_where_they_were():
    from torch_arelief.onnx import ExportError
    from torch_arelief.studio.views import RequestError

    assert ExportError is errors.ExportError
    assert issubclass(ExportError, RuntimeError)
    assert RequestError is errors.RequestError
    assert issubclass(RequestError, errors.ParameterError)
    assert RequestError("no", status=413).status == 413
