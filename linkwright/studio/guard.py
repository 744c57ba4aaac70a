"""What a request must show before any route of the studio sees it: a Host of the loopback
with the studio's port, no other site's Origin, a JSON body when it changes anything, and
the session's token (docs/studio-api.md, *Refusals*). The studio runs jobs and writes
files for whoever passes, so anything else is a 403 that names what to do.
"""

from __future__ import annotations

import asyncio
import html
import secrets
from collections.abc import Awaitable, Callable
from typing import Any

from starlette.requests import Request, cookie_parser
from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response

ASGIApp = Callable[..., Awaitable[None]]

# The names a browser may use for the studio: it listens on 127.0.0.1 only, and a page of
# any other name that reaches it (DNS rebinding: evil.example resolved to 127.0.0.1) reads
# and starts nothing.
LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "[::1]"})
_SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

_AUTH_SCHEME = "token"  # Authorization: token SECRET, as Jupyter's
_OWS = " \t"  # the whitespace HTTP allows around a header's parts (str.strip takes more)


def cookie_name(port: int | None) -> str:
    """The cookie that carries the token: one per port, since cookies are not (two studios
    on 127.0.0.1 must not overwrite each other's)."""
    return f"linkwright-studio-{port or 0}"


def _host_name(value: str) -> tuple[str, str]:
    """The name and the port (``""`` if none) of a Host header or an origin's authority
    (``127.0.0.1:8000``, ``[::1]:8000``)."""
    value = value.lower()
    if value.startswith("["):
        end = value.find("]") + 1
        return value[:end], value[end + 1 :] if value[end : end + 1] == ":" else ""
    name, _, port = value.partition(":")
    return name, port


def refusal(method: str, headers: dict[str, str], port: int | None = None) -> str | None:
    """Why a request is refused before any route sees it (the token aside), or None: a Host
    that is not the loopback's, or names another port than ``port`` (the one the studio
    listens on); for a request that changes anything, an Origin other than the studio's
    own (a web page's form or fetch, another server's page on this machine too; clients
    that send no Origin pass) or a body that is not JSON (a cross-site "simple" request
    cannot send application/json without the browser asking first)."""
    host = headers.get("host", "")
    name, host_port = _host_name(host)
    if name not in LOOPBACK_NAMES or (port is not None and host_port != str(port)):
        return f"the studio answers on the loopback's names and its port only, not Host {host!r}"
    if method in _SAFE_METHODS:
        return None
    origin = headers.get("origin")
    if origin is not None:
        scheme, _, authority = origin.partition("://")
        origin_name, origin_port = _host_name(authority)
        if (
            scheme.lower() != "http"
            or origin_name not in LOOPBACK_NAMES
            or (port is not None and origin_port != str(port))
        ):
            return f"requests from another site ({origin!r}) are refused"
    has_body = headers.get("content-length", "0") != "0" or "transfer-encoding" in headers
    kind = headers.get("content-type", "").split(";")[0].strip(_OWS).lower()
    if has_body and kind != "application/json":
        return f"a request body must be application/json, not {kind or 'none'!r}"
    return None


def same_token(given: str, token: str) -> bool:
    """``given`` is ``token``, compared in constant time (as bytes: a header may hold any
    Latin-1 character, which `secrets.compare_digest` refuses in a str)."""
    return secrets.compare_digest(given.encode("utf-8", "surrogatepass"), token.encode())


def carries_token(headers: dict[str, str], token: str, port: int | None) -> bool:
    """The request carries the session's token: its cookie, or ``Authorization: token
    SECRET`` (scripts)."""
    cookie = cookie_parser(headers.get("cookie", "")).get(cookie_name(port))
    if cookie is not None and same_token(cookie, token):
        return True
    scheme, _, given = headers.get("authorization", "").strip(_OWS).partition(" ")
    return scheme.lower() == _AUTH_SCHEME and same_token(given.strip(_OWS), token)


_WITHOUT_TOKEN = (
    "this studio needs its token: open the URL that `linkwright studio` printed on its "
    "terminal (http://127.0.0.1:PORT/?token=...), or send `Authorization: token ...`"
)
_OLD_TOKEN = (
    "the token in this link is not this studio's (it is new each time the studio starts): "
    "open the URL that `linkwright studio` printed on its terminal"
)


def _refused_page(message: str) -> Response:
    """The small page a browser gets instead of the studio."""
    body = (
        '<!doctype html><html lang="en"><meta charset="utf-8"><title>linkwright studio</title>'
        f"<h1>linkwright studio</h1><p>{html.escape(message[:1].upper() + message[1:])}.</p>"
        "</html>"
    )
    return HTMLResponse(body, status_code=403, headers={"Cache-Control": "no-store"})


def _refused(message: str, source: str | None = None) -> Response:
    error = {"message": message, "source": source, "field": None}
    return JSONResponse({"error": error}, status_code=403)


class Guard:
    """ASGI middleware: every HTTP request passes `refusal`, then shows the session's
    ``token``, or is a 403 naming why.

    The page's address with the right ``?token=`` sets the cookie and redirects to the
    clean address; any other request must carry the cookie or the header
    (`carries_token`). The cookie is HttpOnly (no script reads it) and SameSite=Strict
    (no other site's page sends it).
    """

    def __init__(self, app: ASGIApp, token: str) -> None:
        self.app = app
        self.token = token

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        refused = self._check(scope)
        if refused is not None:
            await refused(scope, receive, send)
            return
        sent: set[str] = set()

        async def sending(message: dict[str, Any]) -> None:
            if not message.get("more_body"):  # the start, and the body's last part
                sent.add(message["type"])
            await send(message)

        try:
            await self.app(scope, receive, sending)
        except asyncio.CancelledError:
            # The server is stopping with this request still open (a client that sent half
            # a body, a job's event stream): it gets an answer or its end, and that is no
            # error to report.
            if "http.response.start" not in sent:
                error = {"message": "the studio is stopping", "source": None, "field": None}
                await JSONResponse({"error": error}, status_code=503)(scope, receive, send)
            elif "http.response.body" not in sent:
                await send({"type": "http.response.body", "body": b"", "more_body": False})

    def _check(self, scope: dict[str, Any]) -> Response | None:
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        server = scope.get("server")
        port = server[1] if server else None
        why = refusal(scope["method"], headers, port)
        if why is not None:
            return _refused(why)
        page = scope["path"] == "/" and scope["method"] in ("GET", "HEAD")
        if page:
            given = Request(scope).query_params.get("token")
            if given is not None and same_token(given, self.token):
                return self._welcome(port)
            if given is not None:
                return _refused_page(_OLD_TOKEN)
        if carries_token(headers, self.token, port):
            return None
        return _refused_page(_WITHOUT_TOKEN) if page else _refused(_WITHOUT_TOKEN, "token")

    def _welcome(self, port: int | None) -> Response:
        """The cookie, and the page's clean address (the token leaves the address bar and
        the history)."""
        answer = RedirectResponse("/", status_code=303, headers={"Cache-Control": "no-store"})
        answer.set_cookie(cookie_name(port), self.token, path="/", httponly=True, samesite="strict")
        return answer
