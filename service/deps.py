"""Request-scoped dependencies: settings, a database session, the caller's team."""

from __future__ import annotations

from typing import Annotated, Iterator

from fastapi import Depends, HTTPException, Request, Security, status
from fastapi.security import APIKeyHeader
from sqlalchemy.orm import Session

from demcal.settings import Settings
from storage.keys import team_for_key
from storage.models import Team

API_KEY_HEADER = "X-API-Key"
_api_key = APIKeyHeader(name=API_KEY_HEADER, auto_error=False,
                        description="a key from `demcal-admin create-key --team NAME`")


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.sessions() as session:
        yield session


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_session)]


def get_team(session: SessionDep, key: Annotated[str | None, Security(_api_key)]) -> Team:
    team = team_for_key(session, key) if key else None
    if team is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, f"missing, unknown or revoked API key (header {API_KEY_HEADER})",
                            headers={"WWW-Authenticate": API_KEY_HEADER})
    return team


TeamDep = Annotated[Team, Depends(get_team)]
