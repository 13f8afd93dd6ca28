"""API key → team, remembered for a few seconds in this API process (setting `api_key_cache_s`).

Every request authenticates its key: without this cache, a database read even for a `304 Not Modified`. The price
is that a key revoked with `demcal-admin revoke-key` goes on working in each API process for at most
`api_key_cache_s` after its last check there. Only keys found valid are kept, by their SHA-256 (what the database
keeps, never the key itself), at most MAX_ENTRIES of them, the least recently used going first.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from typing import Callable, NamedTuple

from demcal.storage.keys import key_digest
from demcal.storage.models import Team

MAX_ENTRIES = 4096
"""Keys remembered at once per process (about 200 bytes each): far more than the teams' active keys."""


class _Entry(NamedTuple):
    checked_at: float
    team_id: int
    team_name: str


class KeyCache:
    def __init__(self, ttl_s: float, clock: Callable[[], float] = time.monotonic, max_entries: int = MAX_ENTRIES):
        self.ttl_s = ttl_s
        self._clock = clock
        self._max_entries = max_entries
        self._entries: OrderedDict[str, _Entry] = OrderedDict()
        self._lock = threading.Lock()

    def team(self, key: str, look_up: Callable[[str], Team | None]) -> Team | None:
        """The key's team: remembered if it was checked less than ttl_s ago, else `look_up(key)` (the database)."""
        if self.ttl_s <= 0:
            return look_up(key)
        digest = key_digest(key)
        now = self._clock()
        with self._lock:
            entry = self._entries.get(digest)
            if entry is not None and now - entry.checked_at < self.ttl_s:
                self._entries.move_to_end(digest)
                # A new, transient object per request: no ORM instance is shared between sessions or threads.
                return Team(id=entry.team_id, name=entry.team_name)
            self._entries.pop(digest, None)
        team = look_up(key)
        if team is not None:
            with self._lock:
                self._entries[digest] = _Entry(now, team.id, team.name)
                self._entries.move_to_end(digest)
                while len(self._entries) > self._max_entries:
                    self._entries.popitem(last=False)
        return team

    def __len__(self) -> int:
        return len(self._entries)
