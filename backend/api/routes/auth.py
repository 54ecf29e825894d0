"""``/api/v1/auth``: log in with a token (a session cookie for browsers), log out, who am I."""

from __future__ import annotations

from datetime import timedelta

from fastapi import APIRouter, HTTPException, Response, status
from pydantic import BaseModel, Field

from backend.api.auth import (
    SESSION_COOKIE,
    ReaderDep,
    issue_session,
    principal_for_token,
)
from backend.api.deps import ServicesDep
from backend.api.schemas import SafeStr
from backend.core.clock import utcnow

router = APIRouter(prefix="/auth", tags=["auth"])


class LoginBody(BaseModel):
    token: SafeStr = Field(min_length=1, max_length=512, description="The user's bearer token.")


class WhoAmI(BaseModel):
    name: str | None = Field(description="The user; null when auth is off.")
    role: str = Field(description="operator or reviewer (operator when auth is off).")
    auth_enabled: bool


class LoginResult(WhoAmI):
    expires_at: str = Field(description="When the session ends (UTC, ISO 8601).")


@router.post("/login")
def login(body: LoginBody, services: ServicesDep, response: Response) -> LoginResult:
    """Exchange a user's token for a session cookie (HttpOnly, SameSite=Strict)."""
    settings = services.settings
    if not settings.auth_enabled:
        raise HTTPException(
            status.HTTP_409_CONFLICT, "this service has no users configured: nothing to log in to"
        )
    principal = principal_for_token(settings, body.token)
    if principal is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "the token is not valid")
    response.set_cookie(
        SESSION_COOKIE,
        issue_session(settings, principal),
        max_age=settings.session_max_age_s,
        httponly=True,
        samesite="strict",
        secure=settings.cookie_secure,
        path="/",
    )
    expires = utcnow() + timedelta(seconds=settings.session_max_age_s)
    return LoginResult(
        name=principal.name, role=principal.role, auth_enabled=True, expires_at=expires.isoformat()
    )


@router.post("/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout() -> Response:
    """Forget the session cookie."""
    response = Response(status_code=status.HTTP_204_NO_CONTENT)
    response.delete_cookie(SESSION_COOKIE, path="/")
    return response


@router.get("/me")
def whoami(who: ReaderDep, services: ServicesDep) -> WhoAmI:
    """The user this request authenticates as (401 without a credential when auth is on)."""
    if who is None:
        return WhoAmI(name=None, role="operator", auth_enabled=services.settings.auth_enabled)
    return WhoAmI(name=who.name, role=who.role, auth_enabled=True)
