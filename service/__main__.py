"""`demcal-api`: serve the API with uvicorn."""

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
    args = parser.parse_args()
    settings = get_settings()
    try:
        engine = engine_from_settings(settings)
        check_schema(engine)
        engine.dispose()
    except SchemaOutdated as error:
        sys.exit(f"demcal-api: {error}")
    uvicorn.run("demcal.service.main:create_app", factory=True, host=args.host, port=args.port)


if __name__ == "__main__":
    main()
