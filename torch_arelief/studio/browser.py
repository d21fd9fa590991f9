"""Starting a headless chromium for the studio's tests, benchmarks and users' scripts (Playwright).

Debian's ``chromium`` package is driven through its executable path (no
Playwright browser download); WebGL2 runs on SwiftShader, so no GPU is needed.
"""

from __future__ import annotations

import os
from typing import Any

__all__ = ["CHROMIUM", "BROWSER_ARGS", "launch_chromium"]

#: The chromium executable (``ARELIEF_CHROMIUM`` overrides Debian's path).
CHROMIUM = os.environ.get("ARELIEF_CHROMIUM", "/usr/bin/chromium")

#: Headless, no network chatter (updates, sync, first-run pages), WebGL2 through ANGLE on SwiftShader.
BROWSER_ARGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-dev-shm-usage",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
)


def launch_chromium(playwright: Any, executable: str | None = None) -> Any:
    """``playwright.chromium.launch`` with the executable and :data:`BROWSER_ARGS`.

    Raises:
        FileNotFoundError: no executable at the path (install Debian's ``chromium``).
    """
    exe = executable or CHROMIUM
    if not os.path.exists(exe):
        raise FileNotFoundError(f"no chromium at {exe} (apt-get install chromium, or set ARELIEF_CHROMIUM)")
    return playwright.chromium.launch(executable_path=exe, args=list(BROWSER_ARGS), headless=True)
