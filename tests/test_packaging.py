"""The wheel carries its data and its metadata: one version, MIT, the entry point, the paper cited.

``make package`` runs this file; the wheel is built from a copy of the tree, without build
isolation (no download), so that the checkout stays clean.
"""

from __future__ import annotations

import email.parser
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from torch_arelief._version import __version__

tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11")

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
PACKAGE = ROOT / "torch_arelief"
#: Folders whose every non-Python file must be in the wheel: the studio page, the shaders, the style GLSL.
DATA_FOLDERS = ("studio/static", "render/shaders", "styles/glsl")


def _source_data() -> set[str]:
    names = set()
    for folder in DATA_FOLDERS:
        for path in (PACKAGE / folder).rglob("*"):
            if path.is_file() and path.suffix != ".py" and "__pycache__" not in path.parts:
                names.add(path.relative_to(ROOT).as_posix())
    return names


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> zipfile.ZipFile:
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(PACKAGE, src / "torch_arelief", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    out = tmp_path_factory.mktemp("wheel")
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(src)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    (path,) = out.glob("torch_arelief-*.whl")
    return zipfile.ZipFile(path)


def _dist_info(wheel: zipfile.ZipFile, name: str) -> str:
    (member,) = [n for n in wheel.namelist() if re.fullmatch(rf"torch_arelief-[^/]+\.dist-info/{name}", n)]
    return wheel.read(member).decode("utf-8")


@pytest.mark.slow
def test_wheel_carries_the_package_data(wheel: zipfile.ZipFile) -> None:
    names = set(wheel.namelist())
    data = _source_data()
    assert any(n.endswith(".html") for n in data) and any(n.endswith(".js") for n in data), "the studio page"
    assert any(n.startswith("torch_arelief/styles/glsl/") for n in data), "the style shaders"
    assert not data - names, f"missing from the wheel: {sorted(data - names)}"
    assert "torch_arelief/py.typed" in names
    modules = {p.relative_to(ROOT).as_posix() for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts}
    assert not modules - names, f"modules missing from the wheel: {sorted(modules - names)}"
    assert not [n for n in names if n.startswith(("tests/", "benchmarks/", "docs/", "examples/"))]


@pytest.mark.slow
def test_wheel_metadata(wheel: zipfile.ZipFile) -> None:
    meta = email.parser.Parser().parsestr(_dist_info(wheel, "METADATA"))
    assert meta["Name"] == "torch_arelief"
    assert meta["Version"] == __version__
    assert meta["License-Expression"] == "MIT"
    assert "LICENSE" in meta.get_all("License-File")
    assert _dist_info(wheel, "licenses/LICENSE").startswith("MIT License")
    assert meta["Requires-Python"] == PYPROJECT["project"]["requires-python"]
    assert "Typing :: Typed" in meta.get_all("Classifier")
    assert any(u.endswith("10.1145/1401032.1401076") for u in meta.get_all("Project-URL"))
    assert meta["Description-Content-Type"] == "text/markdown"
    entry = _dist_info(wheel, "entry_points.txt")
    assert re.search(r"^\[console_scripts\]\s*\narelief = torch_arelief\.cli:main$", entry, re.M), entry


def test_version_is_single_sourced() -> None:
    # pyproject reads the version from _version.py; nothing else states it
    assert "version" in PYPROJECT["project"]["dynamic"] and "version" not in PYPROJECT["project"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "torch_arelief._version.__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+", __version__)
    import torch_arelief

    assert torch_arelief.__version__ == __version__


def test_changelog_has_this_version() -> None:
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+)\] - (\d{4}-\d{2}-\d{2})$", text, re.M)
    assert releases and releases[0][0] == __version__, "the newest CHANGELOG entry is the package's version"
    versions = [tuple(int(x) for x in v.split(".")) for v, _ in releases]
    assert versions == sorted(versions, reverse=True), "newest first"
    assert "Keep a Changelog" in text


def test_licence_and_citation() -> None:
    assert PYPROJECT["project"]["license"] == "MIT"
    assert (ROOT / "LICENSE").read_text(encoding="utf-8").startswith("MIT License")
    import yaml

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert cff["cff-version"] == "1.2.0" and cff["version"] == __version__ and cff["license"] == "MIT"
    paper = cff["preferred-citation"]
    assert paper["doi"] == "10.1145/1401032.1401076" and paper["year"] == 2008
    assert paper["title"] == "Shading with Apparent Relief"
    assert [a["family-names"] for a in paper["authors"]] == ["Vergne", "Barla", "Granier", "Schlick"]
    assert "SIGGRAPH 2008" in paper["collection-title"]
