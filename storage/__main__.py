"""`demcal-db upgrade`: bring the configured database to the latest schema."""

from __future__ import annotations

import argparse

from demcal.settings import get_settings
from storage.database import create_database_engine, head_revision, upgrade_database


def main() -> None:
    parser = argparse.ArgumentParser(prog="demcal-db", description=__doc__)
    parser.add_argument("action", choices=["upgrade"])
    parser.parse_args()
    settings = get_settings()
    # Creating the engine first makes the SQLite file's folder and sets WAL.
    create_database_engine(settings.database_url).dispose()
    upgrade_database(settings.database_url)
    print(f"database at revision {head_revision()}: {settings.database_url}")


if __name__ == "__main__":
    main()
