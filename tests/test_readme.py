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


# ------------------------------------------------ the front page (#27): short, and it points into the docs
def _relative_links(text: str) -> list[str]:
    links = re.findall(r"\]\(([^)\s]+)\)", text)
    return [link for link in links if not re.match(r"[a-z]+:", link)]


def test_readme_is_a_front_page() -> None:
    assert README.count("\n") <= 300, "the README is the front page: at most 300 lines, the rest lives in docs/"
    for heading in (
        "## Quick start",
        "## From Python",
        "## From the command line",
        "## The painting studio",
        "## Documentation",
        "## Citing",
    ):
        assert f"\n{heading}\n" in README, heading
    assert "pip install" in README and "10.1145/1401032.1401076" in README
    assert "![](docs/images/studio.png)" in README


def test_readme_links_resolve() -> None:
    for link in _relative_links(README):
        path, _, anchor = link.partition("#")
        assert (ROOT / path).exists(), f"README links {link}, which does not exist"
        if anchor:
            headings = re.findall(r"^#+ (.+)$", (ROOT / path).read_text(), re.M)
            slugs = {re.sub(r"[^\w\- ]", "", h).strip().lower().replace(" ", "-") for h in headings}
            assert anchor in slugs, f"README links {link}: no heading with that anchor"


def test_readme_links_every_guide() -> None:
    linked = {link.partition("#")[0] for link in _relative_links(README)}
    pages = {p.relative_to(ROOT).as_posix() for p in (ROOT / "docs" / "guides").glob("*.md")}
    assert not pages - linked, f"guides the front page does not link: {sorted(pages - linked)}"


def test_readme_cli_examples_parse() -> None:
    from torch_arelief.cli import build_parser

    block = README.split("## From the command line", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    commands = [line.split("#", 1)[0].split() for line in block.splitlines() if line.startswith("arelief ")]
    assert len(commands) == 3
    for argv in commands:
        args = build_parser().parse_args(argv[1:])
        assert args.command == argv[1]
