"""The README's Python example runs as written and its claims about the set-up hold."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_has_the_two_setup_commands() -> None:
    quick = README.split("## Quick start", 1)[1].split("##", 1)[0]
    assert "make demo" in quick and "make test" in quick
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^TORCH\s*\?=\s*torch==", makefile, re.M), "the torch pin lives in the Makefile"
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def test_readme_pictures_exist() -> None:
    for path in re.findall(r"!\[\]\((docs/images/[^)]+)\)", README):
        assert (ROOT / path).is_file(), path


@pytest.mark.gl
def test_readme_python_example_runs(shared_meshes: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    code = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    code = code.replace("../shared/meshes/", f"{shared_meshes}/").replace("(512, 512)", "(96, 96)")
    code = code.replace("pixel=(256, 300)", "pixel=(48, 50)")
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)  # noqa: S102 - our own documentation
    image = scope["image"]
    assert image.shape == (1, 1, 96, 96)
    assert torch.isfinite(image).all() and image.std() > 0.05
