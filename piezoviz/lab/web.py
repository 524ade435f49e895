"""The lab page: the table of benches served over HTTP, pushed to the browser as it changes.

An aiohttp application (aiohttp: one well-kept package that is the asyncio
server, its server-sent events and websockets, TLS with client certificates, and
the client the tests and the benchmark read the page with).  Routes:

- ``GET /``: the page (``page.html``: no script or style from anywhere else);
- ``GET /events``: server-sent events, one JSON object per change,
  ``{"rows": [...], "full": bool, "pushed": ms}``: every row on connecting, then the
  rows that changed, at most every :data:`PUSH_PERIOD_S` s (``pushed``: when the event
  was written, and each row's ``heard``: when the lab heard its last step, both in ms
  since 1970, to time a change's way to the page);
- ``GET /api/benches``: every row, now (JSON);
- ``POST /api/stop/<bench>``, ``POST /api/stop``: a bench's Stop, every bench's
  (Stop all); the answer (JSON) once the board gave it;
- ``POST /api/view/<bench>``: the address of the bench's live rerun view
  (:mod:`piezoviz.lab.views`), started if need be.

A POST must carry the header ``X-Piezoviz-Lab: stop``, which another site's page
cannot send here (a browser asks first, and the page never answers yes): no
other page in the browser can stop a robot.  On loopback the page answers to
loopback host names only (no DNS rebinding); a password, when asked for, guards
every route (:class:`~piezoviz.lab.access.PageAccess`).  The server runs in a
thread of its own (:meth:`LabPage.start`, :meth:`LabPage.close`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import threading
import time
from collections.abc import Awaitable, Callable
from importlib import resources
from typing import Any, Final, Self

from aiohttp import web

from piezoviz.errors import PiezovizError
from piezoviz.lab.access import REALM, PageAccess, is_loopback
from piezoviz.lab.listen import Lab
from piezoviz.lab.table import BenchRow
from piezoviz.lab.views import LiveViews
from piezoviz.service import Service

__all__ = ["POST_HEADER", "PUSH_PERIOD_S", "LabPage"]

#: How often the table is looked at for changes to push (s): a change is on the page
#: within this and the browser's own time.
PUSH_PERIOD_S: Final = 0.2
#: A comment sent to a quiet event stream this often (s), so that proxies keep it open.
KEEPALIVE_S: Final = 15.0
#: The header every POST carries (see the module doc).
POST_HEADER: Final = ("X-Piezoviz-Lab", "stop")
_SECURITY_HEADERS: Final = {
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
        "connect-src 'self'; img-src 'self' data:; frame-ancestors 'none'; base-uri 'none'; "
        "form-action 'none'"
    ),
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}
Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]
#: Each Stop's arrival from the page at DEBUG (its way on: :mod:`piezoviz.lab.listen`).
log = logging.getLogger(__name__)


def _event(message: dict[str, Any]) -> str:
    """One server-sent event carrying ``message`` as JSON, stamped with when it was
    written (``pushed``, ms since 1970)."""
    return f"data: {json.dumps({**message, 'pushed': round(time.time() * 1000)})}\n\n"


async def _send(response: web.StreamResponse, text: str) -> bool:
    """Write to an event stream; False when its reader has gone (the page was closed)."""
    try:
        await response.write(text.encode())
    except ConnectionResetError:
        return False
    return True


def _page() -> bytes:
    return resources.files("piezoviz.lab").joinpath("page.html").read_bytes()


class LabPage(Service):
    """The page of ``lab``'s benches, served as ``access`` says (see the module doc).

    ``views``: the live rerun views the page links to (None: no links).
    """

    def __init__(
        self,
        lab: Lab,
        access: PageAccess | None = None,
        *,
        views: LiveViews | None = None,
        push_period: float = PUSH_PERIOD_S,
    ) -> None:
        self.lab = lab
        self.access = access or PageAccess()
        self.views = views
        self.push_period = push_period
        self._html = _page()
        self._epoch = time.time() - lab.clock()  # the lab's clock to s since 1970
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._failure: BaseException | None = None
        self._stopping: asyncio.Event | None = None
        self._news: asyncio.Event | None = None  # a Stop's news: look at the table now
        self._changed: asyncio.Condition | None = None
        self._rows: dict[str, dict[str, Any]] = {}
        self._version = 0
        self._runner: web.AppRunner | None = None
        self.port = 0
        lab.on_stop_news(self._stop_news)

    @property
    def url(self) -> str:
        """Where the page is (its host as bound; ``127.0.0.1`` for a page on every address)."""
        host = self.access.host
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        host = f"[{host}]" if ":" in host else host
        return f"{self.access.scheme}://{host}:{self.port}/"

    def _json(self, rows: list[BenchRow]) -> dict[str, dict[str, Any]]:
        """The rows for the page, by bench, each with when its last step was heard
        (``heard``: ms since 1970, None: none)."""
        return {
            r.bench: {
                **r.to_json(),
                "heard": round(1000 * (self._epoch + r.advanced_at))
                if math.isfinite(r.advanced_at)
                else None,
            }
            for r in rows
        }

    # -- the application ---------------------------------------------------------------
    def app(self) -> web.Application:
        app = web.Application(middlewares=[self._guard])
        app.router.add_get("/", self._index)
        app.router.add_get("/events", self._events)
        app.router.add_get("/api/benches", self._benches)
        app.router.add_post("/api/stop", self._stop_all)
        app.router.add_post("/api/stop/{bench}", self._stop)
        app.router.add_post("/api/view/{bench}", self._view)
        return app

    @web.middleware
    async def _guard(self, request: web.Request, handler: Handler) -> web.StreamResponse:
        """Host names, the password and the POST header (see the module doc)."""
        if is_loopback(self.access.host) and not is_loopback(request.url.host or ""):
            raise web.HTTPMisdirectedRequest(
                text="this page answers to a loopback address only (127.0.0.1)\n"
            )
        if not self.access.admits(request.headers.get("Authorization")):
            raise web.HTTPUnauthorized(
                headers={"WWW-Authenticate": f'Basic realm="{REALM}", charset="UTF-8"'},
                text="the lab page asks for its password\n",
            )
        if request.method == "POST" and request.headers.get(POST_HEADER[0]) != POST_HEADER[1]:
            raise web.HTTPForbidden(
                text=f"a Stop comes from the lab page (the header {POST_HEADER[0]} is missing)\n"
            )
        response = await handler(request)
        response.headers.update(_SECURITY_HEADERS)
        return response

    async def _index(self, request: web.Request) -> web.Response:
        return web.Response(body=self._html, content_type="text/html", charset="utf-8")

    async def _benches(self, request: web.Request) -> web.Response:
        rows = await asyncio.to_thread(self.lab.rows)
        return web.json_response({"rows": [r.to_json() for r in rows]})

    async def _events(self, request: web.Request) -> web.StreamResponse:
        assert self._changed is not None
        assert self._stopping is not None
        response = web.StreamResponse(
            headers={"Content-Type": "text/event-stream", "X-Accel-Buffering": "no"}
        )
        response.headers.update(_SECURITY_HEADERS)
        await response.prepare(request)
        views = self.views is not None
        # every row as it is now (the last look may be older than this visitor)
        sent = self._json(await asyncio.to_thread(self.lab.rows))
        seen = self._version
        rows = list(sent.values())
        if not await _send(response, _event({"rows": rows, "full": True, "views": views})):
            return response
        while not self._stopping.is_set():
            if seen != self._version:
                seen = self._version
                changed = [row for bench, row in self._rows.items() if sent.get(bench) != row]
                if changed:
                    sent.update((row["bench"], row) for row in changed)
                    event = _event({"rows": changed, "full": False, "views": views})
                    if not await _send(response, event):
                        return response
            quiet = False
            async with self._changed:
                if seen == self._version and not self._stopping.is_set():
                    try:
                        await asyncio.wait_for(self._changed.wait(), KEEPALIVE_S)
                    except TimeoutError:
                        quiet = True
            if quiet and not await _send(response, ": still here\n\n"):
                return response
        return response

    async def _stop(self, request: web.Request) -> web.Response:
        bench = request.match_info["bench"]
        log.debug("bench %s: Stop clicked on the page (its request arrived)", bench)
        try:
            answer = await asyncio.to_thread(self.lab.stop, bench)
        except PiezovizError as exc:
            return web.json_response({"bench": bench, "ok": False, "text": str(exc)}, status=404)
        return web.json_response(
            {"bench": bench, "ok": answer.ok, "text": answer.text, "waiting": answer.waiting}
        )

    async def _stop_all(self, request: web.Request) -> web.Response:
        answers = await asyncio.to_thread(self.lab.stop_all)
        return web.json_response(
            {"answers": [{"bench": b, "ok": a.ok, "text": a.text} for b, a in answers.items()]}
        )

    async def _view(self, request: web.Request) -> web.Response:
        bench = request.match_info["bench"]
        if self.views is None:
            return web.json_response({"bench": bench, "error": "no live views here"}, status=404)
        if bench not in self.lab.table.benches():
            return web.json_response({"bench": bench, "error": "no such bench"}, status=404)
        try:
            url = await asyncio.to_thread(self.views.url, bench)
        except PiezovizError as exc:
            return web.json_response({"bench": bench, "error": str(exc)}, status=503)
        return web.json_response({"bench": bench, "url": url})

    def _stop_news(self) -> None:
        """A Stop went, or its board answered (any thread): pushed at once, not at the next
        push period."""
        loop, news = self._loop, self._news
        if loop is not None and news is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                loop.call_soon_threadsafe(news.set)

    async def _watch(self) -> None:
        """Look at the table every push period, and at once on a Stop's news; wake the
        event streams when it changed."""
        assert self._changed is not None
        assert self._stopping is not None
        assert self._news is not None
        while not self._stopping.is_set():
            self._news.clear()
            rows = self._json(self.lab.rows())
            if rows != self._rows:
                self._rows = rows
                self._version += 1
                async with self._changed:
                    self._changed.notify_all()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._news.wait(), self.push_period)
        async with self._changed:
            self._changed.notify_all()

    # -- the server's thread -----------------------------------------------------------
    def start(self) -> Self:
        """Listen (the address is taken or refused before this returns) and serve."""
        if self._thread is not None:
            raise RuntimeError("the lab page is already served")
        ssl_context = self.access.ssl_context()
        self._thread = threading.Thread(
            target=self._serve, args=(ssl_context,), name="lab-page", daemon=True
        )
        self._thread.start()
        self._ready.wait()
        if self._failure is not None:
            self._thread.join(5.0)
            raise PiezovizError(
                f"the lab page cannot listen on {self.access.host}:{self.access.port}: "
                f"{getattr(self._failure, 'strerror', None) or self._failure}"
            )
        return self

    def _serve(self, ssl_context: Any) -> None:
        loop = self._loop = asyncio.new_event_loop()
        try:
            try:
                loop.run_until_complete(self._open(ssl_context))
            except OSError as exc:
                self._failure = exc
                return
            finally:
                self._ready.set()
            loop.run_until_complete(self._until_stopped())
        finally:
            loop.run_until_complete(loop.shutdown_default_executor())
            loop.close()

    async def _open(self, ssl_context: Any) -> None:
        self._stopping = asyncio.Event()
        self._news = asyncio.Event()
        self._changed = asyncio.Condition()
        self._runner = web.AppRunner(self.app(), access_log=None, shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.TCPSite(
            self._runner, self.access.host, self.access.port, ssl_context=ssl_context
        )
        try:
            await site.start()
        except OSError:
            await self._runner.cleanup()
            raise
        self.port = site.port

    async def _until_stopped(self) -> None:
        assert self._stopping is not None
        assert self._runner is not None
        watch = asyncio.create_task(self._watch())
        await self._stopping.wait()
        await watch
        await self._runner.cleanup()

    def close(self) -> None:
        """Stop serving (open event streams end); the lab itself is its owner's to close."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        if self._loop is not None and self._stopping is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stopping.set)
            self._stop_news()
        thread.join(10.0)
