"""Shared fixtures: real meshes from ../shared/meshes, GL availability, devices."""

from __future__ import annotations

import contextlib
import functools
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import torch

torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))

ROOT = Path(__file__).resolve().parents[1]
SHARED_MESHES = Path(os.environ.get("ARELIEF_MESHES", ROOT.parent / "shared" / "meshes"))

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.fixture(params=DEVICES)
def device(request: pytest.FixtureRequest) -> torch.device:
    return torch.device(request.param)


@pytest.fixture
def shared_meshes() -> Path:
    """The folder of real meshes; skips with the reason when it is absent."""
    if not SHARED_MESHES.is_dir():
        pytest.skip(f"real meshes not found at {SHARED_MESHES} (set ARELIEF_MESHES or check out ../shared)")
    return SHARED_MESHES


@functools.lru_cache(maxsize=1)
def gl_unavailable_reason() -> str | None:
    """None when a headless EGL context can be made, else why not."""
    try:
        import moderngl
    except ImportError:
        return "moderngl is not installed (pip install 'torch_arelief[gl]')"
    try:
        ctx = moderngl.create_standalone_context(backend="egl")
        ctx.release()
    except Exception as exc:  # noqa: BLE001 - any failure means: no context here
        return f"no headless EGL context: {exc}"
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    reason = None
    for item in items:
        if "gl" in item.keywords:
            if reason is None:
                reason = gl_unavailable_reason() or ""
            if reason:
                item.add_marker(pytest.mark.skip(reason=reason))


@pytest.fixture(scope="module")
def browser():
    """A headless chromium for the studio's browser tests (one per test module), or a skip with the reason."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install 'torch_arelief[test]')")
    from torch_arelief.studio.browser import CHROMIUM, launch_chromium

    if not Path(CHROMIUM).exists():
        pytest.skip(f"no chromium at {CHROMIUM} (apt-get install chromium, or set ARELIEF_CHROMIUM)")
    pw = sync_playwright().start()
    try:
        b = launch_chromium(pw)
    except Exception as exc:  # noqa: BLE001 - any failure to start means: no browser here
        pw.stop()
        pytest.skip(f"chromium could not be started: {exc}")
    yield b
    b.close()
    pw.stop()


def look_example():
    """``examples/look.py`` as a module: the procedural meshes, the shapes drawn at random and the
    issue #25 measures, rendered as ``arelief render`` does."""
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import look
    finally:
        sys.path.pop(0)
    return look


def open_studio_page(browser, url: str, **page_kwargs):
    """A studio page at ``url``, ready (``studio.ready()``): ``(page, errors)``; ``page.api_requests``
    collects the URLs of its ``/api/`` requests. A chromium without WebGL2 skips, with the reason."""
    pg = browser.new_page(**page_kwargs)
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.api_requests = []  # type: ignore[attr-defined]
    pg.on("request", lambda r: pg.api_requests.append(r.url) if "/api/" in r.url else None)
    pg.goto(url)
    try:
        pg.evaluate("window.studio.ready()")
    except Exception as exc:  # noqa: BLE001
        if "WebGL2" in str(exc):
            pg.close()
            pytest.skip(f"this chromium has no WebGL2: {exc}")
        raise
    return pg, errors


@contextlib.contextmanager
def static_site(folder: Path):
    """The standard library's file server on ``folder`` in its own process (no arelief code serves
    it), on a free loopback port; yields its URL once it answers."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    srv = subprocess.Popen(
        [sys.executable, "-m", "http.server", str(port), "--bind", "127.0.0.1", "-d", str(folder)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        url = f"http://127.0.0.1:{port}/"
        for _ in range(100):
            try:
                urllib.request.urlopen(url, timeout=1).close()
                break
            except OSError:
                time.sleep(0.05)
        yield url
    finally:
        srv.terminate()
        srv.wait(10)
