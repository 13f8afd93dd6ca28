"""The FastAPI application."""

from __future__ import annotations

import asyncio
import time
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Callable

from fastapi import FastAPI, Response, status
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from pydantic.json_schema import models_json_schema

from demcal.parameters import MICROPARAMETERS
from demcal.presets import SAMPLE_PRESETS
from demcal.service import errors
from demcal.service.keycache import KeyCache
from demcal.service.optimizer_schemas import default_optimizer, optimizer_methods
from demcal.service.ratelimit import RateLimiter
from demcal.service.routes import calibrations, events, exports, lab_files, sensitivities
from demcal.service.schemas import CalibrationRequest, SensitivityRequest
from demcal.service.uploads import shutdown_parsing_pool
from demcal.settings import Settings, get_settings
from demcal.statuses import FINISHED_JOB_STATUSES, EvaluationStatus, JobStatus
from demcal.storage.database import (
    check_schema,
    create_session_factory,
    database_health,
    engine_from_settings,
)

STATIC_DIR = Path(__file__).resolve().parent / "static"
# The page loads only its own script and style and talks only to this API; no other site may frame it.
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
                               "frame-ancestors 'none'; base-uri 'none'; form-action 'self'",
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
}


def create_app(settings: Settings | None = None, clock: Callable[[], float] = time.monotonic) -> FastAPI:
    """The app; `clock` (seconds) times its rate limits and its key cache (tests pass their own)."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        engine = engine_from_settings(settings)
        check_schema(engine)
        app.state.settings = settings
        app.state.rate_limiter = RateLimiter(clock)
        app.state.key_cache = KeyCache(settings.api_key_cache_s, clock)
        app.state.sessions = create_session_factory(engine)
        app.state.session_slots = asyncio.Semaphore(settings.database_pool_size + settings.database_max_overflow)
        yield
        shutdown_parsing_pool()
        engine.dispose()

    app = FastAPI(
        title="demcal",
        description="Calibrates Yade JCFpm microparameters against triaxial compression curves by "
        "Generalized Simulated Annealing, scored with the R2 reliability factor.",
        version="0.1.0",
        lifespan=lifespan,
    )
    errors.install(app)

    @app.middleware("http")
    async def security_headers(request, call_next):
        response = await call_next(request)
        response.headers.update(SECURITY_HEADERS)
        return response

    app.include_router(calibrations.router)
    app.include_router(exports.router)
    app.include_router(events.router)
    app.include_router(sensitivities.router)
    app.include_router(lab_files.router)

    def openapi() -> dict:
        # The submission route reads its body itself (JSON or multipart), so
        # its schema is added here for the docs.
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
            _, definitions = models_json_schema(
                [(CalibrationRequest, "validation"), (SensitivityRequest, "validation")],
                ref_template="#/components/schemas/{model}"
            )
            schema.setdefault("components", {}).setdefault("schemas", {}).update(definitions["$defs"])
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's documented way to extend the schema

    @app.get("/health", tags=["service"],
             summary="Up, the database it uses (503 when that is unreachable) and the executor its settings name")
    def health(response: Response) -> dict:
        database, error = database_health(app.state.sessions.kw["bind"])
        # What DEMCAL_EXECUTOR and DEMCAL_DASK_SCHEDULER say where the API runs (the API never connects to it).
        kind = settings.executor_kind()
        executor: dict = {"kind": kind}
        if kind == "dask":
            executor["scheduler"] = settings.dask_scheduler
        elif kind == "local":
            executor["max_parallel_simulations"] = settings.max_parallel_simulations
        if error is not None:
            response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
            return {"status": "database unreachable", "database": database, "error": error, "executor": executor}
        return {"status": "ok", "database": database, "executor": executor}

    @app.get("/parameters", tags=["service"], summary="The microparameters: names, units, Table 3.2 values, bounds")
    def parameters() -> dict:
        return {
            "parameters": [
                {"name": p.name, "symbol": p.symbol, "description": p.description, "unit": p.unit,
                 "default": p.default, "thesis_bounds": p.thesis_bounds}
                for p in MICROPARAMETERS.values()
            ],
            "optimizer_defaults": default_optimizer().model_dump(),
            "optimizer_methods": optimizer_methods(),
            "job_statuses": {"all": list(JobStatus), "finished": sorted(FINISHED_JOB_STATUSES)},
            "evaluation_statuses": list(EvaluationStatus),
            "sample_presets": {name: preset.to_dict() for name, preset in SAMPLE_PRESETS.items()},
        }

    @app.get("/", include_in_schema=False)
    def web_page() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html")

    app.mount("/ui", StaticFiles(directory=STATIC_DIR), name="ui")

    return app
