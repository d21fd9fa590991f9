"""The docs site's sources: the generated performance page is current, examples run, pages are well formed.

``make docs`` builds the site itself (Sphinx, warnings as errors); these are the checks that need no build.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts and "generated" not in p.parts)


def test_performance_page_is_generated_from_the_results() -> None:
    from benchmarks import docs_page

    page = (DOCS / "guides" / "performance.md").read_text(encoding="utf-8")
    assert page == docs_page.page(), "stale: run `make docs-performance`"
    # every result file has its section, and every target it records is on the page with its verdict
    import json

    for path in sorted((ROOT / "benchmarks").glob("*.json")):
        assert f"`benchmarks/{path.name}`" in page, path.name
        for target in docs_page._targets(json.loads(path.read_text(encoding="utf-8")), []):
            verdict = {True: "yes", False: "no", None: "–"}[target.get("pass")]
            row = [line for line in page.splitlines() if line.startswith(f"| {target['target']} |")]
            assert row and row[0].endswith(f" | {verdict} |"), (path.name, target["target"])


def test_performance_page_check_fails_when_stale(tmp_path: Path) -> None:
    from benchmarks import docs_page

    out = tmp_path / "performance.md"
    assert docs_page.main([str(out), "--check"]) == 1  # absent
    assert docs_page.main([str(out)]) == 0
    assert docs_page.main([str(out), "--check"]) == 0
    out.write_text(out.read_text() + "edited by hand\n")
    assert docs_page.main([str(out), "--check"]) == 1


def test_section_renders_what_the_file_holds() -> None:
    from benchmarks import docs_page

    data = {
        "machine": {"cpu": "X", "cores": 2, "torch": "t", "date": "2026-01-02T03:04:05"},
        "targets": [{"target": "a / b", "value": 1.5, "op": "<=", "limit": 2, "pass": True}],
        "speed": {"ms": 3.25, "rows": [{"size": 64, "ms": 1.0}, {"size": 128, "ms": 4.0}]},
    }
    text = docs_page.section("x.json", data)
    assert "Machine: X, 2 cores; torch t; date 2026-01-02 03:04." in text
    assert "| a / b | 1.5 | <= 2 | yes |" in text
    assert "| speed / ms | 3.25 |" in text
    assert "| 64 | 1 |" in text and "| 128 | 4 |" in text


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(DOCS).as_posix())
def test_page_headings(page: Path) -> None:
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    levels = [len(m) for m in re.findall(r"^(#+) ", text, re.M)]
    if page.name in ("changelog.md",):  # an include of CHANGELOG.md
        return
    assert levels and levels[0] == 1, "a page starts with one # heading"
    assert levels.count(1) == 1, "one title per page"
    assert all(b <= a + 1 for a, b in zip(levels, levels[1:])), f"a heading level skipped: {levels}"


def test_notes_are_dated() -> None:
    for note in (DOCS / "notes").glob("*.md"):
        assert re.fullmatch(r"\d{4}-\d{2}-\d{2}-[a-z0-9-]+\.md", note.name), note.name


def test_no_page_links_outside_the_docs() -> None:
    # Sphinx checks links inside docs/; a link out of it (../../export/README.md) would break on the site
    for page in PAGES:
        for link in re.findall(r"\]\(([^)\s]+)\)", page.read_text(encoding="utf-8")):
            if re.match(r"[a-z]+:", link) or link.startswith("#"):
                continue
            target = (page.parent / link.partition("#")[0]).resolve()
            assert DOCS in target.parents or target == DOCS, f"{page.name} links {link}, outside docs/"


def test_deployment_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("onnxruntime", reason="the onnx extra (pip install 'torch_arelief[onnx]')")
    text = (DOCS / "guides" / "deployment.md").read_text(encoding="utf-8")
    code = text.split("## onnxruntime from Python", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "deployment.md", "exec"), scope)  # noqa: S102 - our own documentation
    assert scope["image"].shape == (1, 1, 96, 96)
    assert float((scope["image"] - scope["shader"](scope["normal"], scope["mask"])).abs().max()) < 1e-4
    assert 0.05 < float(scope["image"].std())
