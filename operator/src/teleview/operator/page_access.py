"""Who may open the operator page, and from where: Jupyter's way.

Each role (``pilot``: steers, zooms, takes control; ``viewer``: watches) has a secret token. The URL the
operator prints carries it (``?token=…``); the page trades it for an HttpOnly, SameSite=Strict cookie
and the token leaves the address bar. Every request needs the token or the cookie (401 otherwise). A
``Host`` that is not this server's (DNS rebinding: a name of the attacker's resolving to 127.0.0.1) gets
403, and so does a WebSocket upgrade from a page of another origin (a cross-site WebSocket hijack: a
page on another port of this host is the same *site*, so SameSite alone does not keep its cookie back).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import secrets
from collections import Counter
from collections.abc import Awaitable, Callable, Mapping
from pathlib import Path

from aiohttp import hdrs, web

ROLES = ("pilot", "viewer")
#: A token from a file must be at least this long (one made here is 43 characters, 256 bits).
MIN_TOKEN_CHARS = 16
SESSION_CONTEXT = b"teleview operator page session"
#: Where a request that passed carries its role, for the handlers.
ROLE = web.RequestKey("role", str)

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


class TokenError(ValueError):
    """A token file that cannot be used: missing, unreadable, too short, or the same as another role's."""


def load_tokens(files: Mapping[str, str | None]) -> dict[str, str]:
    """Each role's token: read from its file (``operator.tokens``), else made now."""
    tokens: dict[str, str] = {}
    for role in ROLES:
        path = files.get(role)
        if path is None:
            tokens[role] = secrets.token_urlsafe(32)
            continue
        try:
            token = Path(path).read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise TokenError(f"operator.tokens.{role}: cannot read {path}: {exc}") from None
        if len(token) < MIN_TOKEN_CHARS or not token.isprintable() or " " in token:
            raise TokenError(
                f"operator.tokens.{role}: {path} must hold one token of at least {MIN_TOKEN_CHARS} "
                "characters, without spaces (make one with: python3 -c 'import secrets; "
                "print(secrets.token_urlsafe(32))')"
            )
        tokens[role] = token
    if tokens["pilot"] == tokens["viewer"]:
        raise TokenError("operator.tokens: the pilot's and the viewer's tokens must differ")
    return tokens


class PageAccess:
    """The checks every request to the page passes (:meth:`middleware`), and what they refused."""

    def __init__(
        self, tokens: Mapping[str, str], *, port: int, tls: bool, hostnames: tuple[str, ...] = ()
    ) -> None:
        self._tokens = dict(tokens)
        self.port, self.tls = port, tls
        #: Names (besides IP literals and ``localhost``) the page may be reached by: the station's.
        self.hostnames = frozenset(h.lower() for h in hostnames)
        #: Cookies are not kept apart by port: two pages on one host each have their own.
        self.cookie_name = f"teleview_session_{port}"
        self.refused: Counter[str] = Counter()

    @property
    def scheme(self) -> str:
        return "https" if self.tls else "http"

    def url(self, host: str, role: str) -> str:
        """The URL to open as ``role``, token and all."""
        shown = f"[{host}]" if ":" in host else host
        return f"{self.scheme}://{shown}:{self.port}/?token={self._tokens[role]}"

    def _session(self, role: str) -> str:
        """The cookie of a role: derived from its token, so it outlives a restart with fixed tokens."""
        digest = hmac.new(self._tokens[role].encode(), SESSION_CONTEXT, hashlib.sha256).hexdigest()
        return f"{role}.{digest}"

    def _role_of_token(self, token: str) -> str | None:
        for role, expected in self._tokens.items():
            if hmac.compare_digest(token.encode(), expected.encode()):
                return role
        return None

    def role(self, request: web.Request) -> tuple[str | None, bool]:
        """Who is asking (None: nobody we know), and whether it was by the URL's token."""
        token = request.query.get("token")
        if token is None:
            scheme, _, value = request.headers.get(hdrs.AUTHORIZATION, "").partition(" ")
            token = value.strip() if scheme.lower() == "token" else None
        if token is not None:
            return self._role_of_token(token), "token" in request.query
        cookie = request.cookies.get(self.cookie_name, "")
        role = cookie.partition(".")[0]
        if role in self._tokens and hmac.compare_digest(cookie.encode(), self._session(role).encode()):
            return role, False
        return None, False

    def host_allowed(self, host: str | None) -> bool:
        """An IP literal (a rebinding needs a name), ``localhost``, or a configured name, on our port."""
        if not host:
            return False
        name, port = _split_host(host.lower())
        default = 443 if self.tls else 80
        if (port if port is not None else default) != self.port:
            return False
        if name in self.hostnames or name == "localhost":
            return True
        try:
            ipaddress.ip_address(name)
        except ValueError:
            return False
        return True

    def origin_allowed(self, request: web.Request) -> bool:
        """A browser's upgrade names the page that opens it: it must be this one (a client that is not a
        browser sends none, and has shown its token or cookie)."""
        origin = request.headers.get(hdrs.ORIGIN)
        return origin is None or origin.lower() == f"{self.scheme}://{request.host.lower()}"

    @web.middleware
    async def middleware(self, request: web.Request, handler: Handler) -> web.StreamResponse:
        if not self.host_allowed(request.host):
            self.refused["host"] += 1
            raise web.HTTPForbidden(text=f"teleview operator: not served as {request.host!r}\n")
        role, by_url = self.role(request)
        if role is None:
            self.refused["unauthorized"] += 1
            raise web.HTTPUnauthorized(
                text="teleview operator: open the page by the URL with ?token=... that "
                "`teleview operator` (or `teleview demo`) printed\n"
            )
        upgrade = request.headers.get(hdrs.UPGRADE, "").lower() == "websocket"
        if upgrade and not self.origin_allowed(request):
            self.refused["origin"] += 1
            raise web.HTTPForbidden(text="teleview operator: a page of another origin may not connect\n")
        request[ROLE] = role
        if by_url and request.method == "GET" and not upgrade:  # the token leaves the address bar
            redirect = web.HTTPSeeOther(request.rel_url.without_query_params("token"))
            redirect.set_cookie(
                self.cookie_name,
                self._session(role),
                httponly=True,
                samesite="Strict",
                secure=self.tls,
                path="/",
            )
            raise redirect
        return await handler(request)


def _split_host(host: str) -> tuple[str, int | None]:
    """``name[:port]`` or ``[v6][:port]``, as a ``Host`` header spells it."""
    if host.startswith("["):
        name, _, rest = host[1:].partition("]")
        port = rest.removeprefix(":")
    else:
        name, _, port = host.partition(":") if host.count(":") == 1 else (host, "", "")
    if not port:
        return name, None
    return name, int(port) if port.isdigit() else -1
