"""Requests per API key and kind, at most so many in any minute (in this API process)."""

from __future__ import annotations

import hashlib
import math
import threading
import time
from collections import deque
from typing import Callable

WINDOW_S = 60.0


class RateLimiter:
    """A sliding log per (key, kind): a request is let through when fewer than the limit came in the last minute."""

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._clock = clock
        self._requests: dict[tuple[str, str], deque[float]] = {}
        self._lock = threading.Lock()

    def retry_after(self, key: str, kind: str, per_minute: int) -> float | None:
        """None when this request may go (it is counted), else the seconds until one may."""
        now = self._clock()
        # Keys are secrets: only a digest is kept.
        slot = (hashlib.sha256(key.encode()).hexdigest()[:32], kind)
        with self._lock:
            log = self._requests.setdefault(slot, deque())
            while log and log[0] <= now - WINDOW_S:
                log.popleft()
            if len(log) >= per_minute:
                return max(log[0] + WINDOW_S - now, 0.0)
            log.append(now)
            return None


def retry_after_header(seconds: float) -> dict[str, str]:
    return {"Retry-After": str(max(1, math.ceil(seconds)))}
