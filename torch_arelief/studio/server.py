"""The studio's web server: a Starlette app serving the page and the per-pixel inputs.

Endpoints (all answer errors as ``{"error": message}`` with a 4xx status):

- ``GET /`` the page; ``GET /static/...`` its modules, styles and shaders.
- ``GET /api/config`` styles, presets, meshes, defaults and limits.
- ``POST /api/session`` a new per-tab session id.
- ``POST /api/view`` (JSON :class:`~torch_arelief.studio.views.ViewParams` + ``session``)
  the framed float16 per-pixel inputs of that view (see :mod:`.views`).
- ``GET /api/arm/preset?name=&size=``, ``GET /api/arm/initial``, ``GET /api/toon?name=``
  framed float32 textures.
- ``POST /api/arm/load`` (a PNG body) the texture ``ARM.load`` reads from it.
- ``POST /api/arm/save`` (a framed texture) the PNG ``ARM.save`` writes.
- ``POST /api/export/onnx`` (a framed ARM with the style in the header) an ONNX model.
"""
from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import secrets
import tempfile
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any, AsyncIterator, Awaitable, Callable


from ..checks import require
from ..errors import AReliefError
from ..styles.registry import STYLES
from .views import (
    MAX_ARM_SIZE, MAX_UPLOAD_BYTES, MAX_VIEW_SIZE, STUDIO_STYLES, MeshLibrary, RequestError, View, ViewParams,
    style_info, view_defaults,
    ViewRenderer, decode_texture, encode_texture, error_message, pack_view, unframe,
)

__all__ = ["create_app", "StudioState", "StudioServer", "is_loopback", "STATIC_DIR", "MAX_SESSIONS"]

STATIC_DIR = Path(__file__).resolve().parent / "static"
#: Sessions (tabs) kept at once; the least recently used is forgotten beyond this.
MAX_SESSIONS = 64

log = logging.getLogger("torch_arelief.studio")


class Session:
    """One tab's server-side state: its last view."""

    def __init__(self, sid: str) -> None:
        self.id = sid
        self.view: View | None = None
        self.lock = asyncio.Lock()  # one view at a time per tab, in order


class StudioState:
    """What the app holds: meshes, the GL renderer, sessions and the defaults the page starts from.

    Args:
        mesh: the MESH given on the command line (or ``None``: the built-in scene).
        meshes: the ``--meshes`` folder, or ``None``.
        arm: the starting ARM (a preset name or a PNG path), or ``None`` for the style's default.
        style: the starting style.
        size: ``(H, W)`` of the view.
    """

    def __init__(
        self,
        mesh: str | Path | None = None,
        meshes: str | Path | None = None,
        arm: str | None = None,
        style: str = "cel",
        size: tuple[int, int] = (512, 512),
    ) -> None:
        from ..pipeline import DEFAULT_ARMS, load_arm

        if style not in STUDIO_STYLES:
            raise RequestError(f"style: expected one of {', '.join(STUDIO_STYLES)}, got {style!r}")
        h, w = size
        if not (8 <= h <= MAX_VIEW_SIZE and 8 <= w <= MAX_VIEW_SIZE):
            raise RequestError(f"size: expected sides in [8, {MAX_VIEW_SIZE}], got {w}x{h}")
        self.library = MeshLibrary(mesh, meshes)
        self.style = style
        self.size = (h, w)
        self.arm = load_arm(arm, DEFAULT_ARMS.get(style, "convexity"))
        self.arm_spec = arm
        self.renderer = ViewRenderer(self.library)
        self.sessions: OrderedDict[str, Session] = OrderedDict()
        self.export_lock = threading.Lock()

    def session(self, sid: Any) -> Session:
        if not isinstance(sid, str) or sid not in self.sessions:
            raise RequestError(f"session: unknown session {sid!r}; POST /api/session first", 404)
        self.sessions.move_to_end(sid)
        return self.sessions[sid]

    def new_session(self) -> Session:
        sid = secrets.token_hex(8)
        self.sessions[sid] = Session(sid)
        while len(self.sessions) > MAX_SESSIONS:
            self.sessions.popitem(last=False)
        return self.sessions[sid]

    def close(self) -> None:
        self.renderer.close()


# ------------------------------------------------------------------ helpers
def _json_error(status: int, message: str) -> Any:
    from starlette.responses import JSONResponse

    return JSONResponse({"error": message}, status_code=status)


def _endpoint(fn: Callable[..., Awaitable[Any]]) -> Callable[..., Awaitable[Any]]:
    """Turn the library's typed errors into 4xx answers (5xx for the unexpected, logged)."""
    async def wrapped(request: Any) -> Any:
        try:
            return await fn(request)
        except Exception as exc:  # noqa: BLE001 - every failure becomes an answer; the server keeps serving
            status, message = error_message(exc)
            if status >= 500:
                log.exception("studio: %s %s failed", request.method, request.url.path)
            return _json_error(status, message)
    wrapped.__name__ = fn.__name__
    return wrapped


async def _body(request: Any, limit: int = MAX_UPLOAD_BYTES) -> bytes:
    """The request body, refused with 413 beyond ``limit`` bytes (before reading it when it says so)."""
    cl = request.headers.get("content-length")
    if cl is not None:
        try:
            n = int(cl)
        except ValueError:
            raise RequestError(f"Content-Length: expected an integer, got {cl!r}") from None
        if n > limit:
            raise RequestError(f"body: {n} bytes is larger than the limit of {limit} bytes", 413)
    chunks: list[bytes] = []
    total = 0
    async for chunk in request.stream():
        total += len(chunk)
        if total > limit:
            raise RequestError(f"body: larger than the limit of {limit} bytes", 413)
        chunks.append(chunk)
    return b"".join(chunks)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


async def _json_body(request: Any) -> Any:
    raw = await _body(request)
    try:
        return json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError) as exc:
        raise RequestError(f"body: malformed JSON ({exc})") from None


def _binary(data: bytes, media_type: str = "application/octet-stream", filename: str | None = None) -> Any:
    from starlette.responses import Response

    headers = {"Cache-Control": "no-store"}
    if filename:
        headers["Content-Disposition"] = f'attachment; filename="{filename}"'
    return Response(data, media_type=media_type, headers=headers)


def _preset_size(text: Any) -> int:
    try:
        size = int(text)
    except (TypeError, ValueError):
        raise RequestError(f"size: expected an integer, got {text!r}") from None
    if not 2 <= size <= MAX_ARM_SIZE:
        raise RequestError(f"size: expected an integer in [2, {MAX_ARM_SIZE}], got {size}")
    return size


def _style_module(header: dict[str, Any], arm: Any) -> Any:
    """The torch module of the page's current style and controls (for the ONNX export)."""
    from ..arm import ARM
    from ..pipeline import build_shader
    from ..render.camera import Light
    from ..styles.xtoon import TOON_PRESETS

    style = header.get("style")
    if style not in STUDIO_STYLES:
        raise RequestError(f"style: expected one of {', '.join(STUDIO_STYLES)}, got {style!r}")
    p = ViewParams.from_json({k: header[k] for k in ("sigma", "scale", "light", "contrast", "num_scales")
                              if k in header})
    toon = header.get("toon", "detail")
    if toon not in TOON_PRESETS:
        raise RequestError(f"toon: expected one of {', '.join(TOON_PRESETS)}, got {toon!r}")
    temperature = header.get("temperature")
    if temperature is not None and (isinstance(temperature, bool) or not isinstance(temperature, (int, float))
                                    or not 0 < temperature < 1e3):
        raise RequestError(f"temperature: expected null or a number in (0, 1000), got {temperature!r}")
    spec = STYLES[style]
    if spec.arm is not None and arm.shape[0] not in spec.arm_channels:
        raise RequestError(f"arm: the {style} style reads an ARM of {' or '.join(map(str, spec.arm_channels))} "
                           f"channels, got {arm.shape[0]}")
    # The page draws the per-pixel variant (a stroke redraws single pixels; counter-shading's
    # de-speckled default averages each pixel's neighbours' r), and object-space smoothed normals.
    return build_shader(
        style, arm=None if spec.arm is None else ARM(arm), sigma=p.sigma, scale=p.scale or None,
        light=Light(p.light), toon=toon, contrast=p.contrast, num_scales=p.num_scales,
        temperature=temperature, source="gbuffer", **spec.per_pixel,
    )


# ---------------------------------------------------------------------- app
def create_app(state: StudioState, allowed_hosts: list[str] | None = None) -> Any:
    """The Starlette application serving ``state`` (released on shutdown).

    ``allowed_hosts``: the ``Host`` headers answered (default: this machine's names only, so a web
    page elsewhere cannot reach a loopback studio through DNS rebinding); ``["*"]`` for any.
    """
    require("starlette", "studio", "arelief studio")
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, JSONResponse
    from starlette.routing import Mount, Route
    from starlette.staticfiles import StaticFiles

    from ..arm import ARM, PRESETS
    from ..styles.xtoon import TOON_PRESETS, toon_texture

    async def run_gl(fn: Callable[..., Any], *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(state.renderer.executor, fn, *args)

    async def favicon(request: Any) -> Any:
        from starlette.responses import Response

        return Response(status_code=204)

    async def index(request: Any) -> Any:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-store"})

    @_endpoint
    async def config(request: Any) -> Any:
        from ..pipeline import DEFAULT_ARMS

        h, w = state.size
        return JSONResponse({
            "styles": list(STUDIO_STYLES), "presets": list(PRESETS), "toons": list(TOON_PRESETS),
            "default_arms": DEFAULT_ARMS, "style_info": style_info(), "defaults": view_defaults(),
            "meshes": state.library.names(), "mesh": state.library.default,
            "style": state.style, "width": w, "height": h, "arm": state.arm_spec,
            "limits": {"upload_bytes": MAX_UPLOAD_BYTES, "arm_size": MAX_ARM_SIZE, "view_size": MAX_VIEW_SIZE},
        })

    @_endpoint
    async def meshes(request: Any) -> Any:
        return JSONResponse({"meshes": state.library.names()})

    @_endpoint
    async def session(request: Any) -> Any:
        return JSONResponse({"id": state.new_session().id})

    @_endpoint
    async def view(request: Any) -> Any:
        t0 = time.perf_counter()
        body = await _json_body(request)
        if not isinstance(body, dict):
            raise RequestError(f"view: expected a JSON object, got {type(body).__name__}")
        sess = state.session(body.get("session"))
        params = ViewParams.from_json(body, state.library.default)
        state.library.resolve(params.mesh)  # refuse bad names before queueing GL work
        async with sess.lock:
            v = await run_gl(state.renderer.compute, params)
            sess.view = v
            data = await run_gl(pack_view, v)
        log.debug("view %s in %.1f ms", params, 1e3 * (time.perf_counter() - t0))
        return _binary(data)

    @_endpoint
    async def arm_preset(request: Any) -> Any:
        name = request.query_params.get("name")
        if name not in PRESETS:
            raise RequestError(f"preset: expected one of {', '.join(PRESETS)}, got {name!r}")
        size = _preset_size(request.query_params.get("size", "256"))
        return _binary(encode_texture(ARM.preset(name, size=size).texture, name=name))

    @_endpoint
    async def arm_initial(request: Any) -> Any:
        return _binary(encode_texture(state.arm.texture, name=str(state.arm_spec or "")))

    @_endpoint
    async def toon(request: Any) -> Any:
        name = request.query_params.get("name", "detail")
        if name not in TOON_PRESETS:
            raise RequestError(f"toon: expected one of {', '.join(TOON_PRESETS)}, got {name!r}")
        return _binary(encode_texture(toon_texture(name), name=name))

    @_endpoint
    async def arm_load(request: Any) -> Any:
        raw = await _body(request)
        if not raw.startswith(b"\x89PNG\r\n\x1a\n"):
            raise RequestError("arm: expected a PNG file (it does not start with the PNG signature)", 415)
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "arm.png"
            p.write_bytes(raw)
            try:
                arm = ARM.load(p)
            except AReliefError as exc:
                raise RequestError(f"arm: {exc}") from None
            except Exception as exc:  # noqa: BLE001 - a corrupt PNG is the sender's problem
                raise RequestError(f"arm: not a readable PNG ({type(exc).__name__}: {exc})") from None
        if max(arm.size) > MAX_ARM_SIZE:
            raise RequestError(f"arm: expected at most {MAX_ARM_SIZE} texels a side, got {arm.size}")
        return _binary(encode_texture(arm.texture))

    @_endpoint
    async def arm_save(request: Any) -> Any:
        header, payload = unframe(await _body(request))
        tex = decode_texture(header, payload)
        arm = ARM(tex)
        with tempfile.TemporaryDirectory() as tmp:
            png = arm.save(Path(tmp) / "arm.png").read_bytes()
        return _binary(png, "image/png", "arm.png")

    @_endpoint
    async def export_onnx(request: Any) -> Any:
        header, payload = unframe(await _body(request))
        tex = decode_texture(header, payload)
        module = _style_module(header, tex)

        def work() -> bytes:
            from ..onnx import export_onnx as _export

            with state.export_lock, tempfile.TemporaryDirectory() as tmp:
                path = _export(module, Path(tmp) / "style.onnx", arm_input=False)
                return path.read_bytes()

        from starlette.concurrency import run_in_threadpool

        data = await run_in_threadpool(work)
        return _binary(data, "application/octet-stream", f"{header['style']}.onnx")

    @contextlib.asynccontextmanager
    async def lifespan(app: Any) -> AsyncIterator[None]:
        try:
            yield
        finally:
            state.close()
            log.info("studio: released the GL context")

    async def not_found(request: Any, exc: Any) -> Any:
        return _json_error(getattr(exc, "status_code", 404), f"{request.url.path}: {getattr(exc, 'detail', 'not found')}")

    routes = [
        Route("/", index),
        Route("/favicon.ico", favicon),
        Route("/api/config", config),
        Route("/api/meshes", meshes),
        Route("/api/session", session, methods=["POST"]),
        Route("/api/view", view, methods=["POST"]),
        Route("/api/arm/preset", arm_preset),
        Route("/api/arm/initial", arm_initial),
        Route("/api/arm/load", arm_load, methods=["POST"]),
        Route("/api/arm/save", arm_save, methods=["POST"]),
        Route("/api/toon", toon),
        Route("/api/export/onnx", export_onnx, methods=["POST"]),
        Mount("/static", StaticFiles(directory=STATIC_DIR), name="static"),
    ]
    from starlette.middleware import Middleware
    from starlette.middleware.trustedhost import TrustedHostMiddleware

    hosts = allowed_hosts if allowed_hosts is not None else ["127.0.0.1", "localhost", "::1", "[::1]"]
    app = Starlette(routes=routes, lifespan=lifespan, exception_handlers={404: not_found, 405: not_found},
                    middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=hosts)])
    app.state.studio = state
    return app



# ------------------------------------------------------------------ running
def is_loopback(host: str) -> bool:
    """Whether ``host`` names only this machine (127.0.0.0/8, ::1, localhost)."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _bind(host: str, port: int) -> Any:
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise RequestError(f"--host/--port: cannot listen on {host}:{port} ({exc.strerror or exc})") from None
    sock.set_inheritable(True)
    return sock


def _url(host: str, port: int) -> str:
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


class StudioServer:
    """A studio server on ``host:port`` (``port=0``: a free one), run in this thread or in the background.

    Example (a script driving the page, or a test)::

        with StudioServer(StudioState(size=(256, 256))) as server:
            print(server.url)          # http://127.0.0.1:PORT/

    :meth:`run` blocks (uvicorn then handles SIGINT and SIGTERM: it stops
    accepting, finishes the requests in flight, and the app releases its GL
    context); :meth:`start` / :meth:`stop` run it in a daemon thread.
    """

    def __init__(self, state: StudioState, host: str = "127.0.0.1", port: int = 0, *,
                 log_level: str = "warning", on_started: Callable[[str], None] | None = None) -> None:
        require("uvicorn", "studio", "arelief studio")
        import uvicorn

        self.state = state
        self.host = host
        self.socket = _bind(host, port)
        self.port = int(self.socket.getsockname()[1])
        self.url = _url(host, self.port)
        # On loopback only this machine's names are answered; on another address, any Host.
        self.app = create_app(state, None if is_loopback(host) else ["*"])
        config = uvicorn.Config(self.app, log_level=log_level, lifespan="on", access_log=False,
                                timeout_graceful_shutdown=5)
        url = self.url

        class _Server(uvicorn.Server):
            @contextlib.contextmanager
            def capture_signals(self) -> Any:
                # uvicorn re-raises the SIGINT / SIGTERM it caught once it has shut down, which
                # turns a clean stop into a KeyboardInterrupt or a death by signal; the stop was
                # asked for and done, so the command exits with 0 instead.
                with super().capture_signals():
                    yield
                    self.stopped_by = list(self._captured_signals)
                    self._captured_signals.clear()

            async def startup(self, sockets: Any = None) -> None:
                await super().startup(sockets=sockets)
                if self.started and on_started is not None:
                    on_started(url)

        self._server = _Server(config)
        self._thread: threading.Thread | None = None

    @property
    def started(self) -> bool:
        return bool(self._server.started)

    def run(self) -> None:
        """Serve until SIGINT / SIGTERM (or :meth:`stop`); the GL context is released on the way out."""
        try:
            self._server.run(sockets=[self.socket])
        finally:
            self.socket.close()
            self.state.close()  # idempotent; covers a failed startup, where lifespan never ran

    def start(self, timeout: float = 30.0) -> "StudioServer":
        """Serve from a background thread; returns once the server accepts connections."""
        self._thread = threading.Thread(target=self.run, name="arelief-studio-server", daemon=True)
        self._thread.start()
        t_end = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > t_end:
                raise RequestError(f"the studio server did not start on {self.url}", 500)
            time.sleep(0.02)
        return self

    def stop(self, timeout: float = 30.0) -> None:
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout)

    def __enter__(self) -> "StudioServer":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
