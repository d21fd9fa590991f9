"""The studio's web server: a Starlette app serving the page and the per-pixel inputs.

Endpoints (all answer errors as ``{"error": message}`` with a 4xx status):

- ``GET /`` the page; ``GET /static/...`` its modules, styles and shaders.
- ``GET /api/config`` styles, presets, meshes, defaults and limits.
- ``POST /api/session`` a new per-tab session id.
- ``GET /api/mesh?name=&num_scales=`` the framed mesh the page rasterises itself, with its
  per-vertex curvature and smoothed normals (:func:`~torch_arelief.studio.views.pack_mesh`):
  orbit, zoom, light, sigma and ``L0`` then change nothing on the server. The name of a
  ``--blend`` sequence answers every sampled frame (:func:`~torch_arelief.studio.blend.pack_blend`),
  which the page plays with no further request.
- ``POST /api/view`` (JSON :class:`~torch_arelief.studio.views.ViewParams` + ``session``)
  the framed float16 per-pixel inputs of that view (see :mod:`~torch_arelief.studio.views`).
- ``GET /api/arm/preset?name=&size=``, ``GET /api/arm/initial``, ``GET /api/toon?name=``
  framed float32 textures.
- ``POST /api/arm/load`` (a PNG body) the texture ``ARM.load`` reads from it.
- ``POST /api/arm/save`` (a framed texture) the PNG ``ARM.save`` writes.
- ``POST /api/export/onnx`` (a framed ARM with the style in the header) an ONNX model.

A local service done as Jupyter does it: each launch draws a random token
(``secrets.token_urlsafe``), printed in the URL (``http://127.0.0.1:PORT/?token=...``);
opening that URL sets the token in a ``SameSite=Strict``, ``HttpOnly`` cookie,
and every ``/api/`` request must carry it (that cookie or the
``X-Arelief-Token`` header the page sends): 401 without one, 403 with a wrong
one. A request whose ``Origin`` is not the server's own origin, or that the
browser marks ``Sec-Fetch-Site: cross-site``, gets 403 (a web page elsewhere
can send a ``text/plain`` POST without a preflight, it cannot read the token);
the ``Host`` header must name this server (DNS rebinding). Each endpoint has
its own body limit; decoding, presets, exports and mesh listings run on a
small worker pool with a bounded queue (503 when full), never on the event
loop; a connection that does not deliver a complete request within
:data:`REQUEST_TIMEOUT` seconds is closed, as is one idle for
:data:`KEEP_ALIVE_TIMEOUT` seconds after an answer.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import hmac
import json
import logging
import secrets
import tempfile
import threading
import time
from collections import OrderedDict
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

from ..arm import ARM, PRESETS
from ..checks import require
from ..errors import AReliefError
from ..geometry.smoothing import DEFAULT_NUM_SCALES
from ..onnx import export_onnx as _export
from ..pipeline import DEFAULT_ARMS, build_shader, load_arm
from ..render.camera import Light
from ..styles.registry import STYLES
from ..styles.xtoon import TOON_PRESETS, toon_texture
from .blend import DEFAULT_STEPS, BlendSequence
from .views import (
    MAX_ARM_SIZE,
    MAX_UPLOAD_BYTES,
    MAX_VIEW_SIZE,
    STUDIO_STYLES,
    MeshLibrary,
    RequestError,
    View,
    ViewParams,
    ViewRenderer,
    decode_texture,
    encode_texture,
    error_message,
    pack_mesh,
    pack_view,
    page_config,
    unframe,
)

__all__ = [
    "create_app",
    "StudioState",
    "StudioServer",
    "is_loopback",
    "STATIC_DIR",
    "MAX_SESSIONS",
    "TOKEN_HEADER",
    "MAX_JSON_BYTES",
    "REQUEST_TIMEOUT",
    "KEEP_ALIVE_TIMEOUT",
    "MAX_PENDING",
]

STATIC_DIR = Path(__file__).resolve().parent / "static"
#: Sessions (tabs) kept at once; the least recently used is forgotten beyond this.
MAX_SESSIONS = 64
#: The header (or, without it, the cookie ``arelief_token_PORT``) every ``/api/`` request carries.
TOKEN_HEADER = "X-Arelief-Token"
#: Body limit of the JSON endpoints (a view's parameters are a few hundred bytes).
MAX_JSON_BYTES = 64 * 2**10
#: Seconds a connection has to deliver a complete request (head and body) from its first byte.
REQUEST_TIMEOUT = 20.0
#: Seconds an idle keep-alive connection is kept after an answer.
KEEP_ALIVE_TIMEOUT = 5.0
#: Heavy requests (decoding, presets, exports, views) waiting or running at once; beyond, 503.
MAX_PENDING = 16
#: Connections and requests uvicorn serves at once; beyond, 503.
MAX_CONCURRENCY = 128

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
        blend: keyframe mesh files of a blend-shape sequence (:class:`~torch_arelief.studio.blend.BlendSequence`,
            or one already built), or ``None``; when given the page opens it first and can play it.
        blend_steps: sampled frames per keyframe segment of ``blend``.
    """

    def __init__(
        self,
        mesh: str | Path | None = None,
        meshes: str | Path | None = None,
        arm: str | None = None,
        style: str = "cel",
        size: tuple[int, int] = (512, 512),
        blend: Any = None,
        blend_steps: int | None = None,
    ) -> None:

        if style not in STUDIO_STYLES:
            raise RequestError(f"style: expected one of {', '.join(STUDIO_STYLES)}, got {style!r}")
        h, w = size
        if not (8 <= h <= MAX_VIEW_SIZE and 8 <= w <= MAX_VIEW_SIZE):
            raise RequestError(f"size: expected sides in [8, {MAX_VIEW_SIZE}], got {w}x{h}")
        self.library = MeshLibrary(mesh, meshes)
        self.blend = _blend_sequence(blend, blend_steps)
        self.style = style
        self.size = (h, w)
        self.arm = load_arm(arm, DEFAULT_ARMS.get(style, "convexity"))
        self.arm_spec = arm
        self.renderer = ViewRenderer(self.library)
        self.sessions: OrderedDict[str, Session] = OrderedDict()
        self.export_lock = threading.Lock()

    @property
    def default_mesh(self) -> str:
        """The mesh (or blend sequence) a new page opens."""
        return self.blend.name if self.blend is not None else self.library.default

    def mesh_names(self) -> list[str]:
        """The page's mesh list: the blend sequence first, when there is one."""
        names = self.library.names()
        return [self.blend.name, *names] if self.blend is not None else names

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
def _blend_sequence(blend: Any, steps: int | None) -> Any:
    if blend is None:
        return None
    if isinstance(blend, BlendSequence):
        return blend
    return BlendSequence(blend, DEFAULT_STEPS if steps is None else steps)


def _json_error(status: int, message: str) -> Any:
    from starlette.responses import JSONResponse

    return JSONResponse({"error": message}, status_code=status)


def _endpoint(fn: Callable[..., Awaitable[Any]]) -> Callable[..., Awaitable[Any]]:
    """Turn the library's typed errors into 4xx answers (5xx for the unexpected, logged)."""

    async def wrapped(request: Any) -> Any:
        try:
            return await fn(request)
        except Exception as exc:  # noqa: BLE001 - every failure becomes an answer; the server keeps serving
            if isinstance(exc, (RecursionError, OverflowError)):
                # Only a request can nest or overflow this far (deep JSON, numbers past the float range).
                exc = RequestError(f"request: malformed input ({type(exc).__name__}: {exc})")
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


#: JSON nesting accepted in a request body (a view is one flat object).
MAX_JSON_DEPTH = 32


def _json_depth_ok(raw: bytes, limit: int = MAX_JSON_DEPTH) -> bool:
    """Whether brackets nest at most ``limit`` deep (strings skipped), checked before parsing."""
    depth, in_str, esc = 0, False, False
    for b in raw:
        if in_str:
            if esc:
                esc = False
            elif b == 0x5C:
                esc = True
            elif b == 0x22:
                in_str = False
        elif b == 0x22:
            in_str = True
        elif b in (0x5B, 0x7B):
            depth += 1
            if depth > limit:
                return False
        elif b in (0x5D, 0x7D):
            depth -= 1
    return True


async def _json_body(request: Any, limit: int = MAX_JSON_BYTES) -> Any:
    raw = await _body(request, limit)
    if not _json_depth_ok(raw):
        raise RequestError(f"body: JSON nested deeper than {MAX_JSON_DEPTH} levels")
    try:
        return json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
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

    style = header.get("style")
    if style not in STUDIO_STYLES:
        raise RequestError(f"style: expected one of {', '.join(STUDIO_STYLES)}, got {style!r}")
    p = ViewParams.from_json(
        {k: header[k] for k in ("sigma", "scale", "light", "contrast", "num_scales") if k in header}
    )
    toon = header.get("toon", "detail")
    if toon not in TOON_PRESETS:
        raise RequestError(f"toon: expected one of {', '.join(TOON_PRESETS)}, got {toon!r}")
    temperature = header.get("temperature")
    if temperature is not None and (
        isinstance(temperature, bool) or not isinstance(temperature, (int, float)) or not 0 < temperature < 1e3
    ):
        raise RequestError(f"temperature: expected null or a number in (0, 1000), got {temperature!r}")
    spec = STYLES[style]
    if spec.arm is not None and arm.shape[0] not in spec.arm_channels:
        raise RequestError(
            f"arm: the {style} style reads an ARM of {' or '.join(map(str, spec.arm_channels))} "
            f"channels, got {arm.shape[0]}"
        )
    # The page draws the per-pixel variant (a stroke redraws single pixels; counter-shading's
    # de-speckled default averages each pixel's neighbours' r), and object-space smoothed normals.
    return build_shader(
        style,
        arm=None if spec.arm is None else ARM(arm),
        sigma=p.sigma,
        scale=p.scale or None,
        light=Light(p.light),
        toon=toon,
        contrast=p.contrast,
        num_scales=p.num_scales,
        temperature=temperature,
        source="gbuffer",
        **spec.per_pixel,
    )


# ---------------------------------------------------------------------- app
class _Guard:
    """ASGI middleware: the Origin check, and the per-launch token on the page and every ``/api/`` request."""

    def __init__(self, app: Any, token: str | None) -> None:
        self.app = app
        self.token = token

    async def _refuse(self, send: Any, status: int, message: str) -> None:
        body = json.dumps({"error": message}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": status,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"cache-control", b"no-store"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})

    def _matches(self, given: str | None) -> bool:
        return given is not None and self.token is not None and hmac.compare_digest(given.encode(), self.token.encode())

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers: dict[str, str] = {}
        for k, v in scope.get("headers", ()):
            headers.setdefault(k.decode("latin-1").lower(), v.decode("latin-1"))
        path = scope.get("path", "")
        host = headers.get("host", "")
        origin = headers.get("origin")
        if origin is not None and origin != f"http://{host}":
            await self._refuse(send, 403, f"cross-origin request refused: Origin {origin!r} is not http://{host}")
            return
        if headers.get("sec-fetch-site") == "cross-site":
            await self._refuse(send, 403, "cross-origin request refused (Sec-Fetch-Site: cross-site)")
            return
        if self.token is None or not (path == "/" or path.startswith("/api/")):
            await self.app(scope, receive, send)  # the static modules hold no secret
            return
        port = (scope.get("server") or ("", 0))[1]
        cookie_name = f"arelief_token_{port}"
        cookies: dict[str, str] = {}
        for part in headers.get("cookie", "").split(";"):
            k, _, v = part.strip().partition("=")
            cookies.setdefault(k, v)
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        given = headers.get(TOKEN_HEADER.lower()) or cookies.get(cookie_name)
        from_url = path == "/" and query.get("token", [None])[0]
        if from_url:
            given = from_url
        if not given:
            await self._refuse(
                send, 401, "this studio needs its token: open the URL (with ?token=...) that 'arelief studio' printed"
            )
            return
        if not self._matches(given):
            await self._refuse(send, 403, "wrong token: open the URL (with ?token=...) that 'arelief studio' printed")
            return
        if not from_url:
            await self.app(scope, receive, send)
            return
        cookie = f"{cookie_name}={self.token}; Path=/; HttpOnly; SameSite=Strict".encode()

        async def send_with_cookie(message: Any) -> None:
            if message["type"] == "http.response.start":
                message = dict(message, headers=[*message.get("headers", []), (b"set-cookie", cookie)])
            await send(message)

        await self.app(scope, receive, send_with_cookie)


class _Worker:
    """A small pool for the heavy requests, with a bounded number waiting: the event loop never decodes."""

    def __init__(self, threads: int = 2) -> None:
        self.pool = concurrent.futures.ThreadPoolExecutor(threads, thread_name_prefix="arelief-studio-work")
        self.pending = 0

    def admit(self) -> None:
        if self.pending >= MAX_PENDING:
            raise RequestError(f"busy: {self.pending} requests are being served; try again", 503)
        self.pending += 1

    async def run(self, executor: Any, fn: Callable[..., Any], *args: Any) -> Any:
        self.admit()
        try:
            return await asyncio.get_running_loop().run_in_executor(executor or self.pool, fn, *args)
        finally:
            self.pending -= 1

    def close(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)


def create_app(state: StudioState, allowed_hosts: list[str] | None = None, token: str | None = None) -> Any:
    """The Starlette application serving ``state`` (released on shutdown).

    ``allowed_hosts``: the ``Host`` headers answered (default: this machine's names only, so a web
    page elsewhere cannot reach a loopback studio through DNS rebinding); ``["*"]`` for any.
    ``token``: the secret the page and every ``/api/`` request must carry (``None``: no token,
    for embedding the app behind another guard; the Origin check holds either way).
    """
    require("starlette", "studio", "arelief studio")
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, JSONResponse
    from starlette.routing import Mount, Route
    from starlette.staticfiles import StaticFiles

    worker = _Worker()

    async def run_gl(fn: Callable[..., Any], *args: Any) -> Any:
        return await worker.run(state.renderer.executor, fn, *args)

    async def offload(fn: Callable[..., Any], *args: Any) -> Any:
        return await worker.run(None, fn, *args)

    async def favicon(request: Any) -> Any:
        from starlette.responses import Response

        return Response(status_code=204)

    async def index(request: Any) -> Any:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-store"})

    @_endpoint
    async def config(request: Any) -> Any:

        names = await offload(state.mesh_names)  # a large --meshes folder takes seconds to list
        return JSONResponse(page_config(names, state.default_mesh, state.style, state.size, state.arm_spec))

    @_endpoint
    async def meshes(request: Any) -> Any:
        return JSONResponse({"meshes": await offload(state.mesh_names)})

    @_endpoint
    async def session(request: Any) -> Any:
        await _body(request, MAX_JSON_BYTES)  # read (and bounded) but unused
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
    async def mesh(request: Any) -> Any:
        name = request.query_params.get("name", state.default_mesh)
        text = request.query_params.get("num_scales", str(DEFAULT_NUM_SCALES))
        try:
            num_scales = int(text)
        except ValueError:
            raise RequestError(f"num_scales: expected an int in [0, 8], got {text!r}") from None
        blend = state.blend
        if blend is not None and name == blend.name:
            # the blend-shape sequence: every sampled frame's positions, normals and curvature (blend.py)
            return _binary(await offload(blend.pack, num_scales))
        state.library.resolve(name)  # refuse bad names before queueing work
        return _binary(await offload(lambda: pack_mesh(state.library.load(name), name, num_scales)))

    @_endpoint
    async def arm_preset(request: Any) -> Any:
        name = request.query_params.get("name")
        if name not in PRESETS:
            raise RequestError(f"preset: expected one of {', '.join(PRESETS)}, got {name!r}")
        size = _preset_size(request.query_params.get("size", "256"))
        return _binary(await offload(lambda: encode_texture(ARM.preset(name, size=size).texture, name=name)))

    @_endpoint
    async def arm_initial(request: Any) -> Any:
        return _binary(encode_texture(state.arm.texture, name=str(state.arm_spec or "")))

    @_endpoint
    async def toon(request: Any) -> Any:
        name = request.query_params.get("name", "detail")
        if name not in TOON_PRESETS:
            raise RequestError(f"toon: expected one of {', '.join(TOON_PRESETS)}, got {name!r}")
        return _binary(await offload(lambda: encode_texture(toon_texture(name), name=name)))

    @_endpoint
    async def arm_load(request: Any) -> Any:
        raw = await _body(request)
        if not raw.startswith(b"\x89PNG\r\n\x1a\n"):
            raise RequestError("arm: expected a PNG file (it does not start with the PNG signature)", 415)

        def work() -> bytes:
            with tempfile.TemporaryDirectory() as tmp:
                p = Path(tmp) / "arm.png"
                p.write_bytes(raw)
                try:
                    arm = ARM.load(p)  # the size is checked from the PNG header before decoding
                except AReliefError as exc:
                    raise RequestError(f"arm: {exc}") from None
                except Exception as exc:  # noqa: BLE001 - a corrupt PNG is the sender's problem
                    raise RequestError(f"arm: not a readable PNG ({type(exc).__name__}: {exc})") from None
            if max(arm.size) > MAX_ARM_SIZE:
                raise RequestError(f"arm: expected at most {MAX_ARM_SIZE} texels a side, got {arm.size}")
            return encode_texture(arm.texture)

        return _binary(await offload(work))

    @_endpoint
    async def arm_save(request: Any) -> Any:
        header, payload = unframe(await _body(request))
        tex = decode_texture(header, payload)

        def work() -> bytes:
            with tempfile.TemporaryDirectory() as tmp:
                return ARM(tex).save(Path(tmp) / "arm.png").read_bytes()

        return _binary(await offload(work), "image/png", "arm.png")

    @_endpoint
    async def export_onnx(request: Any) -> Any:
        header, payload = unframe(await _body(request))
        tex = decode_texture(header, payload)
        module = _style_module(header, tex)

        def work() -> bytes:

            with state.export_lock, tempfile.TemporaryDirectory() as tmp:
                path = _export(module, Path(tmp) / "style.onnx", arm_input=False)
                return path.read_bytes()

        data = await offload(work)
        return _binary(data, "application/octet-stream", f"{header['style']}.onnx")

    @contextlib.asynccontextmanager
    async def lifespan(app: Any) -> AsyncIterator[None]:
        try:
            yield
        finally:
            worker.close()
            state.close()
            log.info("studio: released the GL context")

    async def not_found(request: Any, exc: Any) -> Any:
        return _json_error(
            getattr(exc, "status_code", 404), f"{request.url.path}: {getattr(exc, 'detail', 'not found')}"
        )

    routes = [
        Route("/", index),
        Route("/favicon.ico", favicon),
        Route("/api/config", config),
        Route("/api/meshes", meshes),
        Route("/api/session", session, methods=["POST"]),
        Route("/api/view", view, methods=["POST"]),
        Route("/api/mesh", mesh),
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
    app = Starlette(
        routes=routes,
        lifespan=lifespan,
        exception_handlers={404: not_found, 405: not_found},
        middleware=[Middleware(TrustedHostMiddleware, allowed_hosts=hosts), Middleware(_Guard, token=token)],
    )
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


def _protocol() -> type:
    """uvicorn's h11 protocol, closing a connection that has not delivered a whole request in time.

    uvicorn's own ``timeout_keep_alive`` starts only after an answer: a client that
    connects and sends nothing, or one byte at a time, would hold its connection forever.
    """
    import h11
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class _TimedH11(H11Protocol):  # type: ignore[misc]
        _request_timer: asyncio.TimerHandle | None = None

        def _arm(self) -> None:
            if self._request_timer is None:
                self._request_timer = self.loop.call_later(REQUEST_TIMEOUT, self._request_timed_out)

        def _disarm(self) -> None:
            if self._request_timer is not None:
                self._request_timer.cancel()
                self._request_timer = None

        def _request_timed_out(self) -> None:
            self._request_timer = None
            if not self.transport.is_closing() and self.conn.their_state is not h11.DONE:
                self.transport.close()

        def connection_made(self, transport: Any) -> None:
            super().connection_made(transport)
            self._arm()

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            if self.transport.is_closing() or self.conn.their_state is h11.DONE:
                self._disarm()
            else:
                self._arm()  # a request is arriving: it has REQUEST_TIMEOUT from its first byte

        def on_response_complete(self) -> None:
            self._disarm()
            super().on_response_complete()  # idle from here: uvicorn's keep-alive timeout

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

    return _TimedH11


class StudioServer:
    """A studio server on ``host:port`` (``port=0``: a free one), run in this thread or in the background.

    Example (a script driving the page, or a test)::

        with StudioServer(StudioState(size=(256, 256))) as server:
            print(server.page_url)     # http://127.0.0.1:PORT/?token=...
            # /api/ requests carry server.token in the X-Arelief-Token header

    :meth:`run` blocks (uvicorn then handles SIGINT and SIGTERM: it stops
    accepting, finishes the requests in flight, and the app releases its GL
    context); :meth:`start` / :meth:`stop` run it in a daemon thread.
    """

    def __init__(
        self,
        state: StudioState,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        log_level: str = "warning",
        on_started: Callable[[str], None] | None = None,
    ) -> None:
        require("uvicorn", "studio", "arelief studio")
        import uvicorn

        self.state = state
        self.host = host
        self.socket = _bind(host, port)
        self.port = int(self.socket.getsockname()[1])
        #: The server's address, ``http://HOST:PORT/``.
        self.url = _url(host, self.port)
        #: The per-launch secret every ``/api/`` request carries (header or cookie).
        self.token = secrets.token_urlsafe(24)
        #: The URL to open (and the one ``arelief studio`` prints): it sets the token cookie.
        self.page_url = f"{self.url}?token={self.token}"
        # On loopback only this machine's names (and the address bound) are answered; elsewhere any
        # Host (the token still guards every request).
        hosts = ["127.0.0.1", "localhost", "::1", "[::1]", host, f"[{host}]"] if is_loopback(host) else ["*"]
        self.app = create_app(state, hosts, token=self.token)
        config = uvicorn.Config(
            self.app,
            log_level=log_level,
            lifespan="on",
            access_log=False,
            timeout_graceful_shutdown=5,
            http=_protocol(),
            timeout_keep_alive=int(KEEP_ALIVE_TIMEOUT),
            limit_concurrency=MAX_CONCURRENCY,
            h11_max_incomplete_event_size=16 * 2**10,
        )
        url = self.page_url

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

    def start(self, timeout: float = 30.0) -> StudioServer:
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

    def __enter__(self) -> StudioServer:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
