"""Who is asking: bearer tokens, signed login sessions, roles and the Origin rule.

A request carries one credential:

- ``Authorization: Bearer <token>``: a configured user's token (``Settings.users``, compared by
  SHA-256 digest, or a shorthand ``auth_tokens`` entry), or a session token from
  ``POST /api/v1/auth/login`` (what the 3D viewer passes on for the browser that pressed);
- the ``hullscan_session`` cookie that login sets for browsers (HttpOnly, SameSite=Strict).

Operators may do everything; reviewers read. With no user configured every request is
allowed and nobody is recorded (the local one-command set-up). A cookie is sent by the browser
on its own, so a write or a viewer connection that relies on it must also come from an allowed
Origin (the service's own, or one in ``Settings.allowed_origins``): a page elsewhere cannot
drive the cell with an operator's login.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, status
from itsdangerous import BadSignature, SignatureExpired, URLSafeTimedSerializer
from starlette.requests import HTTPConnection

from backend.core.settings import RESERVED_VIEWER_NAME, Role, Settings

SESSION_COOKIE = "hullscan_session"
"""Name of the login cookie."""

_SESSION_SALT = "hullscan.session.v1"
_PROCESS_KEY = secrets.token_urlsafe(32)
"""Signing key when ``Settings.session_secret`` is unset: sessions end with the process."""

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


@dataclass(frozen=True)
class Principal:
    """An authenticated user.

    Attributes:
        name: Recorded on the jobs and rows they create.
        role: ``operator`` or ``reviewer``.
        by_cookie: The credential was the browser's login cookie (the Origin rule applies).
    """

    name: str
    role: Role
    by_cookie: bool = False

    @property
    def is_operator(self) -> bool:
        return self.role == "operator"


VIEWER_PRINCIPAL = Principal(RESERVED_VIEWER_NAME, "reviewer")
"""The 3D page's own reads (start-up, shared views): it holds no token, only sessions
signed with this service's key (``issue_session``)."""


def _digest(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).hexdigest()


def _signer(settings: Settings) -> URLSafeTimedSerializer:
    key = settings.session_secret.get_secret_value() if settings.session_secret else _PROCESS_KEY
    return URLSafeTimedSerializer(key, salt=_SESSION_SALT)


def configured_principals(settings: Settings) -> dict[str, Role]:
    """Every configured user's role by name (shorthand tokens are operators ``token-N``)."""
    roles: dict[str, Role] = {
        f"token-{i + 1}": "operator" for i in range(len(settings.auth_tokens))
    }
    roles.update({u.name: u.role for u in settings.users})
    roles[RESERVED_VIEWER_NAME] = "reviewer"
    return roles


def principal_for_token(settings: Settings, token: str) -> Principal | None:
    """The configured user whose token this is, or None (constant-time comparisons)."""
    found: Principal | None = None
    digest = _digest(token)
    for user in settings.users:
        if hmac.compare_digest(digest, user.token_sha256):
            found = Principal(user.name, user.role)
    for i, plain in enumerate(settings.auth_tokens):
        if hmac.compare_digest(digest, _digest(plain.get_secret_value())):
            found = found or Principal(f"token-{i + 1}", "operator")
    return found


def issue_session(settings: Settings, principal: Principal) -> str:
    """A signed session token for ``principal``, valid ``settings.session_max_age_s``."""
    return str(_signer(settings).dumps({"u": principal.name, "r": principal.role}))


def viewer_token(settings: Settings) -> str:
    """A fresh session token of the 3D page's own read-only identity (:data:`VIEWER_PRINCIPAL`)."""
    return issue_session(settings, VIEWER_PRINCIPAL)


def principal_for_session(settings: Settings, session: str) -> Principal | None:
    """The user of a valid, unexpired session whose user is still configured with that role."""
    try:
        data = _signer(settings).loads(session, max_age=settings.session_max_age_s)
    except (BadSignature, SignatureExpired):
        return None
    if not isinstance(data, dict):
        return None
    name = data.get("u")
    role = configured_principals(settings).get(name) if isinstance(name, str) else None
    if role is None or role != data.get("r"):
        return None
    return Principal(str(name), role)


def authenticate(settings: Settings, conn: HTTPConnection) -> Principal | None:
    """The principal of a request or WebSocket, None when it carries no credential.

    Raises:
        HTTPException: 401 for a credential that is not valid (unknown, expired, forged).
    """
    header = conn.headers.get("authorization", "")
    if header:
        scheme, _, value = header.partition(" ")
        value = value.strip()
        found = None
        if scheme.lower() == "bearer" and value:
            found = principal_for_token(settings, value) or principal_for_session(settings, value)
        if found is None:
            raise _unauthorized("the bearer token is not valid")
        return found
    cookie = conn.cookies.get(SESSION_COOKIE)
    if cookie:
        found = principal_for_session(settings, cookie)
        if found is None:
            raise _unauthorized("the login session is not valid or has expired; log in again")
        return Principal(found.name, found.role, by_cookie=True)
    return None


def origin_allowed(settings: Settings, conn: HTTPConnection) -> bool:
    """Whether the connection's ``Origin`` is the service's own or an allowed one."""
    origin = conn.headers.get("origin")
    if not origin:
        return False
    own = {f"{scheme}://{conn.headers.get('host', '')}" for scheme in ("http", "https")}
    return origin in own or origin in settings.allowed_origins


def _unauthorized(detail: str) -> HTTPException:
    return HTTPException(
        status.HTTP_401_UNAUTHORIZED, detail, headers={"WWW-Authenticate": "Bearer"}
    )


def _settings(conn: HTTPConnection) -> Settings:
    settings: Settings = conn.app.state.services.settings
    return settings


def require_reader(conn: HTTPConnection) -> Principal | None:
    """Any configured user (None when auth is off); 401 without a valid credential."""
    settings = _settings(conn)
    if not settings.auth_enabled:
        return None
    principal = authenticate(settings, conn)
    if principal is None:
        raise _unauthorized("a credential is required: a bearer token or a login session")
    return principal


def require_operator(
    conn: HTTPConnection, principal: Annotated[Principal | None, Depends(require_reader)]
) -> Principal | None:
    """An operator (None when auth is off); 403 for a reviewer or a cookie from elsewhere."""
    settings = _settings(conn)
    if principal is None:
        return None
    if not principal.is_operator:
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            f"user {principal.name!r} is a {principal.role}; this needs an operator",
        )
    unsafe = (
        conn.scope.get("method", "GET") not in SAFE_METHODS or conn.scope["type"] == "websocket"
    )
    if principal.by_cookie and unsafe and not origin_allowed(settings, conn):
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            "this request carries a login cookie but does not come from an allowed Origin",
        )
    return principal


ReaderDep = Annotated[Principal | None, Depends(require_reader)]
"""The reading user (None when auth is off)."""
OperatorDep = Annotated[Principal | None, Depends(require_operator)]
"""The operator making a change (None when auth is off)."""


def recorded_name(principal: Principal | None) -> str | None:
    """What ``created_by`` records for ``principal``."""
    return principal.name if principal is not None else None
