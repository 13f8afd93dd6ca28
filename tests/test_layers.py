"""The floors of docs/architecture.md, checked on every module's imports: the core (demcal/*.py) imports no web,
SQL, subprocess or cluster code and none of the packages built on it; storage imports neither the API nor the
worker; the API and the worker do not import each other; the installed package imports neither the tests nor
their helpers (devtools/) nor the benchmarks; nothing imports the folders under their bare names
(`service`, `worker`, ...), which are installed only as demcal's subpackages."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SUBPACKAGES = ("cli", "service", "storage", "worker", "migrations", "yade_scripts")
OUTSIDE_LIBRARIES = ("fastapi", "starlette", "uvicorn", "httpx", "sqlalchemy", "alembic", "psycopg", "subprocess",
                     "distributed", "dask")
FORBIDDEN = {
    "demcal": OUTSIDE_LIBRARIES + tuple(f"demcal.{name}" for name in SUBPACKAGES),
    "storage": ("fastapi", "starlette", "demcal.service", "demcal.worker", "demcal.cli"),
    "service": ("demcal.worker", "demcal.cli", "subprocess", "distributed"),
    "worker": ("fastapi", "starlette", "demcal.service", "demcal.cli"),
    "cli": ("sqlalchemy", "demcal.storage", "demcal.service", "demcal.worker"),
}
NOT_INSTALLED = ("tests", "devtools", "bench")
"""What the installed package may never import: the tests, their helpers and the benchmarks stay in the repository."""


def imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def modules_of(floor: str) -> list[Path]:
    if floor == "demcal":
        return sorted((ROOT / "demcal").glob("*.py"))
    return sorted(path for path in (ROOT / floor).rglob("*.py") if "__pycache__" not in path.parts)


@pytest.mark.parametrize("floor", sorted(FORBIDDEN))
def test_each_floor_imports_only_what_lies_below_it(floor):
    crossings = [f"{path.relative_to(ROOT)} imports {name}"
                 for path in modules_of(floor) for name in sorted(imported_modules(path))
                 if any(name == bad or name.startswith(bad + ".") for bad in FORBIDDEN[floor] + NOT_INSTALLED)]
    assert modules_of(floor) and not crossings, crossings


def test_no_module_imports_a_folder_by_its_bare_name():
    everywhere = [path for folder in (*SUBPACKAGES, "demcal", *NOT_INSTALLED)
                  for path in modules_of(folder)]
    bare = [f"{path.relative_to(ROOT)} imports {name}" for path in everywhere
            for name in sorted(imported_modules(path)) if name.split(".")[0] in SUBPACKAGES]
    assert not bare, bare


def test_the_subpackages_are_links_to_the_top_level_folders():
    for name in SUBPACKAGES:
        link = ROOT / "demcal" / name
        assert link.is_symlink() and link.resolve() == ROOT / name, link


MAX_MODULE_LINES = 500
"""No production module is longer (issue 26, item 6): a module that grows past it holds more than one thing and is
split at a seam. Production: the installed package (demcal/ and its subpackages, migrations included) and
devtools/."""
LONGER_FOR_NOW: dict[str, int] = {}
"""Modules still over MAX_MODULE_LINES, each at most its length here (none since yade_scripts/triaxial.py's shared
setup moved to common.py)."""


def test_no_production_module_is_over_500_lines():
    lengths = {str(path.relative_to(ROOT)): len(path.read_text().splitlines())
               for folder in ("demcal", *SUBPACKAGES, "devtools") for path in modules_of(folder)}
    too_long = [f"{name}: {count} lines" for name, count in sorted(lengths.items())
                if count > LONGER_FOR_NOW.get(name, MAX_MODULE_LINES)]
    no_longer_long = [name for name in LONGER_FOR_NOW if lengths.get(name, 0) <= MAX_MODULE_LINES]
    assert lengths and not too_long and not no_longer_long, (too_long, no_longer_long)
