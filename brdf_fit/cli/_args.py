"""Argument types shared by the subcommands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

__all__ = ["add_channels_argument", "int_in", "positive_int", "seed", "warn_unconverged"]


def _channels(text: str) -> str:
    from ..channels import canonical_channels
    from ..errors import BRDFFitError

    try:
        return canonical_channels(text)
    except BRDFFitError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_channels_argument(p: argparse.ArgumentParser, auto: str) -> None:
    """``--channels`` (also spelt ``--color`` and ``--colour``) with the choices of
    :mod:`brdf_fit.channels`; ``auto`` says what auto means for a spectral file here."""
    from ..channels import CHANNEL_CHOICES

    p.add_argument(
        "--channels",
        "--color",
        "--colour",
        dest="channels",
        type=_channels,
        default="auto",
        metavar="{" + ",".join(CHANNEL_CHOICES) + "}",
        help=f"colour channels (default auto: {auto} for a spectral file, else the file's own); asis keeps "
        "the file's, rgb is linear sRGB, Y luminance, XYZ CIE XYZ (CIE 1931 2 deg, D65)",
    )


def warn_unconverged(command: str, path: Any, doc: dict[str, Any]) -> None:
    """One line on stderr when a params.json comes from a fit that did not converge; the command
    goes on (the parameters may still be what the user wants to look at)."""
    from ..params_io import unconverged_note

    note = unconverged_note(path, doc)
    if note is not None:
        print(f"brdf-fit {command}: warning: {note}", file=sys.stderr)


def _int_type(ok: Callable[[int], bool], what: str) -> Callable[[str], int]:
    """An ``argparse`` type: an integer for which ``ok`` holds, with an error that says ``what``
    was expected and quotes what was given."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    return parse


#: A random seed: an integer >= 0 (NumPy's generators take no other).
seed = _int_type(lambda v: v >= 0, "an integer >= 0")
#: A count: an integer >= 1.
positive_int = _int_type(lambda v: v >= 1, "a positive integer")


def int_in(lo: int, hi: int, *, power_of_two: bool = False) -> Callable[[str], int]:
    """An integer in ``[lo, hi]`` (a power of two if asked). The upper bounds keep a typo from
    asking for hours of work or more memory than a machine has."""
    if power_of_two:
        return _int_type(lambda v: lo <= v <= hi and not v & (v - 1), f"a power of two in [{lo}, {hi}]")
    return _int_type(lambda v: lo <= v <= hi, f"an integer in [{lo}, {hi}]")
