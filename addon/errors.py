"""Error type for bad user input (files, CLI arguments, preset data)."""

from __future__ import annotations


class InputError(ValueError):
    """Invalid user input.

    The message names where the problem is (file, layer, field) and why, so
    the CLI can print it as-is and exit with status 2.
    """

    def __init__(self, message: str, *, where: str | None = None) -> None:
        self.where = where
        super().__init__(f"{where}: {message}" if where else message)
