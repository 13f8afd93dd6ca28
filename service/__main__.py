"""`demcal-api`: serve the API with uvicorn, in `DEMCAL_API_WORKERS` processes sharing one port."""

from __future__ import annotations

import argparse
import sys

import uvicorn

from demcal.settings import get_settings
from demcal.storage.database import SchemaOutdated, check_schema, engine_from_settings


def main() -> None:
    parser = argparse.ArgumentParser(prog="demcal-api", description=__doc__)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    settings = get_settings()
    parser.add_argument("--workers", type=int, default=settings.api_workers,
                        help="API processes (default: DEMCAL_API_WORKERS, %(default)s)")
    args = parser.parse_args()
    if args.workers < 1:
        parser.error("--workers must be at least 1")
    # The schema is checked here, once, before any process starts; nothing in the API migrates or creates tables
    # (`demcal-admin upgrade` does), so N processes starting at once only read it.
    try:
        engine = engine_from_settings(settings)
        check_schema(engine)
        engine.dispose()
    except SchemaOutdated as error:
        sys.exit(f"demcal-api: {error}")
    # An import string and a factory: with workers > 1 each process imports and makes its own app.
    uvicorn.run("demcal.service.main:create_app", factory=True, host=args.host, port=args.port,
                workers=args.workers)


if __name__ == "__main__":
    main()
