"""One flag name per concept across the commands, and the old spellings kept for a release.

The names every command shares: ``-o/--out`` (where a command writes), ``--servo MODEL``
(the crank's Dynamixel model), ``--no-render`` (no pictures or animation), ``--jobs``
(how many cores). An option renamed to one of them keeps its old name for one release:
`renamed` adds it, hidden from ``--help``, working as the new one does and saying so on
stderr. Only argparse is imported: ``--help`` stays quick.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

# The release in which the old spellings stop working.
REMOVED_IN = "0.3"


class _Renamed(argparse.Action):
    """The old spelling of an option: it parses and stores as the new one does, and prints
    one line on stderr naming the new spelling."""

    def __init__(
        self, option_strings: Sequence[str], dest: str, new: argparse.Action, **kwargs: Any
    ) -> None:
        self.new = new
        super().__init__(
            option_strings,
            dest,
            nargs=new.nargs,
            const=new.const,
            default=argparse.SUPPRESS,
            type=new.type,  # type: ignore[arg-type]  # argparse's own: a callable
            choices=new.choices,
            metavar=new.metavar,
            help=argparse.SUPPRESS,
        )

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        name = max(self.new.option_strings, key=len)
        print(
            f"linkwright {parser.prog.split()[-1]}: {option_string} is now {name}; "
            f"the old name goes in {REMOVED_IN}",
            file=sys.stderr,
        )
        self.new(parser, namespace, values, name)


def renamed(parser: argparse.ArgumentParser, old: str, new: argparse.Action) -> None:
    """Keep ``old`` working as ``new`` (the action `add_argument` returned) for a release."""
    parser.add_argument(old, action=_Renamed, dest=new.dest, new=new)
