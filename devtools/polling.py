"""Concurrent HTTP polling, for the load test and its benchmark."""

from __future__ import annotations

import asyncio
import math
import ssl
import time

import httpx


async def poll(url: str, headers: dict, paths: list[str], clients: int, seconds: float, interval_s: float,
               conditional: bool = False) -> dict:
    """`clients` concurrent clients, each cycling through `paths`, one request per `interval_s`
    (or back to back when a request takes longer), until `seconds` have passed. `conditional` clients send
    back the ETag each path last gave (If-None-Match), as a browser's cache does; 304 is then an answer."""
    latencies: list[float] = []
    failures: list[str] = []
    not_modified = 0
    # One TLS context for all: making one reads the CA bundle (~0.1 s, so 10 s for 100 clients, more on a loaded
    # machine); and the clock starts once every client exists.
    context = ssl.create_default_context()
    deadline = math.inf
    ready = 0
    all_ready = asyncio.Event()

    async def client_loop(number: int) -> None:
        nonlocal not_modified, ready, deadline
        tags: dict[str, str] = {}
        async with httpx.AsyncClient(base_url=url, headers=headers, timeout=30.0, verify=context) as client:
            ready += 1
            if ready == clients:
                deadline = time.monotonic() + seconds
                all_ready.set()
            await all_ready.wait()
            i = number
            await asyncio.sleep(interval_s * number / clients)
            while time.monotonic() < deadline:
                path = paths[i % len(paths)]
                i += 1
                sent = time.monotonic()
                try:
                    response = await client.get(path, headers={"If-None-Match": tags[path]} if path in tags else None)
                except httpx.HTTPError as error:
                    failures.append(f"{path}: {type(error).__name__}: {error}")
                    continue
                latencies.append(time.monotonic() - sent)
                if conditional and "ETag" in response.headers:
                    tags[path] = response.headers["ETag"]
                not_modified += response.status_code == 304
                await asyncio.sleep(max(0.0, interval_s - latencies[-1]))
                if response.status_code not in (200, 304) or "database is locked" in response.text:
                    failures.append(f"{path}: HTTP {response.status_code} {response.text[:200]}")

    await asyncio.gather(*(client_loop(n) for n in range(clients)))
    ordered = sorted(latencies)

    def percentile(p: float) -> float:
        return ordered[min(len(ordered) - 1, int(p / 100 * len(ordered)))] * 1000 if ordered else float("nan")

    return {"requests": len(latencies) + sum("HTTP" not in f for f in failures), "failures": failures,
            "not_modified": not_modified,
            "p50_ms": percentile(50), "p90_ms": percentile(90), "p99_ms": percentile(99),
            "max_ms": ordered[-1] * 1000 if ordered else float("nan"), "seconds": seconds, "clients": clients,
            "interval_s": interval_s}
