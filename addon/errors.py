"""Error type for bad user input (files, CLI arguments, preset data)."""

from __future__ import annotations

import tomllib
from pathlib import Path


class InputError(ValueError):
    """Invalid user input.

    The message names where the problem is (file, layer, field) and why, so
    the CLI can print it as-is and exit with status 2.
    """

    def __init__(self, message: str, *, where: str | None = None) -> None:
        self.where = where
        super().__init__(f"{where}: {message}" if where else message)


def check_table(data, allowed, where: str, required=()) -> None:
    """A parsed TOML/JSON table: a dict with only ``allowed`` keys and every ``required`` one."""
    if not isinstance(data, dict):
        raise InputError("must be a table", where=where)
    unknown = set(data) - set(allowed)
    if unknown:
        raise InputError(f"unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}", where=where)
    for key in required:
        if key not in data:
            raise InputError(f"missing '{key}'", where=where)


def read_toml(path: str | Path) -> dict:
    """A TOML file as a table; a missing, unreadable or malformed file is an InputError naming it."""
    p = Path(path)
    if not p.is_file():
        raise InputError("no such file", where=str(p))
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"malformed TOML: {exc}", where=str(p)) from None
    except OSError as exc:
        raise InputError(f"cannot read ({exc.strerror})", where=str(p)) from None


def check_output_dir(path: str | Path, where: str | None = None) -> Path:
    """Create the folder ``path`` if needed and prove it writable, before any work is done."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / ".mls_write_test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise InputError(f"cannot write there: the output folder is not writable ({exc.strerror})",
                         where=where or str(p)) from None
    return p
