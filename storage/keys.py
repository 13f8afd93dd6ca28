"""API keys: made once, shown once, stored as SHA-256, checked in constant time."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from typing import cast

from sqlalchemy import CursorResult, select, update
from sqlalchemy.orm import Session

from demcal.storage.models import ApiKey, Team, utcnow

KEY_PREFIX = "dmc"


def key_digest(key: str) -> str:
    """What is stored of a key, and all of it that the API's key cache keeps (service/keycache.py)."""
    return hashlib.sha256(key.encode()).hexdigest()


def create_key(session: Session, team_name: str) -> str:
    """A new key for the team (created if new); the caller shows it once, nothing keeps it."""
    team = session.scalar(select(Team).where(Team.name == team_name))
    if team is None:
        team = Team(name=team_name)
        session.add(team)
        session.flush()
    prefix = secrets.token_hex(6)
    key = f"{KEY_PREFIX}_{prefix}_{secrets.token_urlsafe(32)}"
    session.add(ApiKey(team_id=team.id, prefix=prefix, key_sha256=key_digest(key)))
    return key


def revoke_key(session: Session, prefix: str) -> bool:
    result = session.execute(
        update(ApiKey).where(ApiKey.prefix == prefix, ApiKey.revoked_at.is_(None)).values(revoked_at=utcnow())
    )
    return cast(CursorResult, result).rowcount == 1


def team_for_key(session: Session, key: str) -> Team | None:
    parts = key.split("_", 2)
    if len(parts) != 3 or parts[0] != KEY_PREFIX:
        return None
    row = session.scalar(select(ApiKey).where(ApiKey.prefix == parts[1], ApiKey.revoked_at.is_(None)))
    if row is None or not hmac.compare_digest(row.key_sha256, key_digest(key)):
        return None
    return session.get(Team, row.team_id)
