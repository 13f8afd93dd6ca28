"""`demcal-admin`: database migrations and API keys.

  demcal-admin upgrade                  bring the database to the latest schema
  demcal-admin create-key --team NAME   print a new API key for the team (created if new)
  demcal-admin revoke-key PREFIX        revoke the key whose second field is PREFIX
  demcal-admin list-keys
"""

from __future__ import annotations

import argparse
import sys

from sqlalchemy import select

from demcal.settings import get_settings
from demcal.storage.database import (
    SchemaOutdated,
    check_schema,
    create_session_factory,
    engine_from_settings,
    head_revision,
    upgrade_database,
)
from demcal.storage.keys import create_key, revoke_key
from demcal.storage.models import ApiKey, Team


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="demcal-admin", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = parser.add_subparsers(dest="action", required=True)
    actions.add_parser("upgrade")
    create = actions.add_parser("create-key")
    create.add_argument("--team", required=True)
    revoke = actions.add_parser("revoke-key")
    revoke.add_argument("prefix")
    actions.add_parser("list-keys")
    args = parser.parse_args(argv)
    settings = get_settings()
    # Creating the engine makes the SQLite file's folder and sets WAL.
    engine = engine_from_settings(settings)
    if args.action == "upgrade":
        upgrade_database(settings.database_url)
        print(f"database at revision {head_revision()}: {settings.database_url}")
        return
    try:
        check_schema(engine)
    except SchemaOutdated as error:
        sys.exit(f"demcal-admin: {error}")
    sessions = create_session_factory(engine)
    with sessions.begin() as session:
        if args.action == "create-key":
            print(create_key(session, args.team))
        elif args.action == "revoke-key":
            if not revoke_key(session, args.prefix):
                sys.exit(f"demcal-admin: no active key with prefix {args.prefix!r}")
            print(f"revoked {args.prefix}")
        else:
            rows = session.execute(select(ApiKey, Team.name).join(Team, Team.id == ApiKey.team_id)
                                   .order_by(ApiKey.id)).all()
            for key, team in rows:
                print(f"{key.prefix}\t{team}\tcreated {key.created_at:%Y-%m-%d %H:%M}\t"
                      f"{'revoked ' + f'{key.revoked_at:%Y-%m-%d %H:%M}' if key.revoked_at else 'active'}")


if __name__ == "__main__":
    main()
