"""Error answers that can always be sent, and the trailing-slash redirect that trusts nothing the client says.

A validation error echoes what the client sent (its `input`, the names in its `loc`, values quoted in its `msg`).
JSON has no NaN or Infinity, and UTF-8 cannot encode a lone surrogate (JSON's "\\ud800" decodes to one), so such
an echo made the error handler itself fail with a 500. `json_safe` makes any echo sendable.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import RedirectResponse
from starlette.routing import Match
from starlette.types import Receive, Scope, Send

from demcal.storage.database import DATABASE_UNAVAILABLE

log = logging.getLogger("demcal.service")


def json_safe(value: Any) -> Any:
    """`value` (as jsonable_encoder gives it) with every non-finite float as its name ("nan", "inf", "-inf") and
    every string, dictionary keys included, valid UTF-8 (a lone surrogate as its escape, "\\ud800")."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, str):
        return value.encode("utf-8", "backslashreplace").decode("utf-8")
    if isinstance(value, dict):
        return {json_safe(key): json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    return value


async def validation_error(request: Request, error: RequestValidationError) -> JSONResponse:
    """FastAPI's 422 (`detail`: the list of errors), whatever the input held."""
    return JSONResponse(status_code=422, content={"detail": json_safe(jsonable_encoder(error.errors()))})


async def http_error(request: Request, error: StarletteHTTPException) -> Any:
    """FastAPI's answer, with a detail that may quote the client's text made sendable."""
    error.detail = json_safe(error.detail)
    return await http_exception_handler(request, error)


DATABASE_RETRY_AFTER_S = 5
"""What a 503 for an unavailable database tells the client to wait (a restart of PostgreSQL takes seconds)."""


async def database_unavailable(request: Request, error: Exception) -> JSONResponse:
    """The database does not answer (down, restarting, its connection cut): 503 with Retry-After, which a client
    may repeat as is, rather than a 500 that says the request itself broke something. What /health also says then.
    Measured by the soak (bench/soak.py), which restarts PostgreSQL under polls."""
    log.warning("%s %s: database unavailable: %s", request.method, request.url.path, error)
    return JSONResponse(status_code=503, content={"detail": "the database is unavailable; try again shortly"},
                        headers={"Retry-After": str(DATABASE_RETRY_AFTER_S)})


def install(app: FastAPI) -> None:
    """The JSON-safe error handlers, a 503 when the database is unavailable, and a trailing-slash redirect to a
    relative URL."""
    app.add_exception_handler(RequestValidationError, validation_error)  # type: ignore[arg-type]
    for unavailable in DATABASE_UNAVAILABLE:
        app.add_exception_handler(unavailable, database_unavailable)
    app.add_exception_handler(StarletteHTTPException, http_error)  # type: ignore[arg-type]
    app.router.redirect_slashes = False
    not_found = app.router.default

    async def redirect_slashes(scope: Scope, receive: Receive, send: Send) -> None:
        """Starlette's redirect between /a/ and /a, whose Location it builds from the Host header (a cache or a
        link-maker downstream would be sent to whatever host the client named): here a path relative to this
        host, never one starting "//" (which a browser reads as another host)."""
        path = scope["path"]
        if scope["type"] == "http" and path != "/" and not path.startswith("//"):
            other = {**scope, "path": path.rstrip("/") if path.endswith("/") else path + "/"}
            if other["path"] and any(route.matches(other)[0] is not Match.NONE for route in app.router.routes):
                query = scope.get("query_string", b"").decode("latin-1")
                location = other["path"] + (f"?{query}" if query else "")
                await RedirectResponse(location, status_code=307)(scope, receive, send)
                return
        await not_found(scope, receive, send)

    app.router.default = redirect_slashes
