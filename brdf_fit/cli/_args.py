"""Argument types shared by the subcommands."""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["positive_int", "warn_unconverged"]


def warn_unconverged(command: str, path: Any, doc: dict[str, Any]) -> None:
    """One line on stderr when a params.json comes from a fit that did not converge; the command
    goes on (the parameters may still be what the user wants to look at)."""
    from ..params_io import unconverged_note

    note = unconverged_note(path, doc)
    if note is not None:
        print(f"brdf-fit {command}: warning: {note}", file=sys.stderr)


def positive_int(text: str) -> int:
    """An ``argparse`` type: an integer >= 1, with an error that quotes what was given."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v
