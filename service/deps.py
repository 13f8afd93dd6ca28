"""Request-scoped dependencies: settings, a database session, the caller's team."""

from __future__ import annotations

from typing import Annotated, AsyncIterator

from fastapi import Depends, HTTPException, Request, Security, status
from fastapi.security import APIKeyCookie, APIKeyHeader
from sqlalchemy.orm import Session

from demcal.service.ratelimit import retry_after_header
from demcal.settings import Settings
from demcal.storage.keys import team_for_key
from demcal.storage.models import Team

API_KEY_HEADER = "X-API-Key"
API_KEY_COOKIE = "demcal_api_key"
_api_key = APIKeyHeader(name=API_KEY_HEADER, auto_error=False,
                        description="a key from `demcal-admin create-key --team NAME`")
# The web page's EventSource and <img> requests cannot set headers: it keeps the key in a cookie.
_api_key_cookie = APIKeyCookie(name=API_KEY_COOKIE, auto_error=False, description="the same key, for the web page")


def app_settings(request: Request) -> Settings:
    """The settings the app was made with (tests make apps with their own), not the environment's."""
    return request.app.state.settings


async def get_session(request: Request) -> AsyncIterator[Session]:
    # A request holds its session's connection from its first query (the key lookup, in one thread) to its end,
    # also while it waits for a thread to run its route in. Were more requests holding connections than the pool
    # has, every thread could end up waiting for a connection that a request waiting for a thread holds: a
    # deadlock until the pool's timeout (measured: 100 pollers on PostgreSQL, every one of them timing out after
    # 30 s). So at most pool + overflow requests hold a session at once; the others wait here, in the event loop,
    # holding neither a thread nor a connection. The session ends when the route function returns
    # (scope="function"), so an event stream does not keep its slot.
    async with request.app.state.session_slots:
        with request.app.state.sessions() as session:
            yield session


SettingsDep = Annotated[Settings, Depends(app_settings)]
SessionDep = Annotated[Session, Depends(get_session, scope="function")]


def get_team(
    request: Request,
    session: SessionDep,
    key: Annotated[str | None, Security(_api_key)],
    cookie_key: Annotated[str | None, Security(_api_key_cookie)],
) -> Team:
    # A cookie travels with requests another site makes the browser send: it opens only what cannot change
    # anything (cross-site request forgery). Changes need the header, which only the page's own script sets.
    if key is None and cookie_key is not None and request.method not in ("GET", "HEAD"):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, f"the key cookie opens GET requests only: send the key in "
                            f"the {API_KEY_HEADER} header", headers={"WWW-Authenticate": API_KEY_HEADER})
    key = key or cookie_key
    team = request.app.state.key_cache.team(key, lambda checked: team_for_key(session, checked)) if key else None
    if team is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED,
                            f"missing, unknown or revoked API key (header {API_KEY_HEADER})",
                            headers={"WWW-Authenticate": API_KEY_HEADER})
    request.state.api_key = key
    return team


TeamDep = Annotated[Team, Depends(get_team)]

RATE_LIMITED_KINDS = {"submissions": "submissions", "plots": "plots", "event_streams": "event streams"}


def rate_limit(kind: str):
    """A route dependency: at most settings.rate_limit_<kind>_per_minute such requests per key, else 429."""
    setting = f"rate_limit_{kind}_per_minute"

    def check(request: Request, team: TeamDep, settings: SettingsDep) -> None:
        per_minute = getattr(settings, setting)
        wait = request.app.state.rate_limiter.retry_after(request.state.api_key, kind, per_minute)
        if wait is not None:
            raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS,
                                f"more than {per_minute} {RATE_LIMITED_KINDS[kind]} per minute with this key "
                                f"(DEMCAL_{setting.upper()}): retry in {wait:.0f} s", headers=retry_after_header(wait))

    return Depends(check)
