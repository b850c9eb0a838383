"""What darcjax's commands share on the command line: bad input is one line on stderr and exit status 2
(before anything touches the disk), and config fields are overridden by repeated
``--set section.field=value``."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``PROG: error: MESSAGE``, and exit status 2."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def add_overrides(parser: argparse.ArgumentParser, help: str = "override a config field") -> None:
    """Add ``--set SECTION.FIELD=VALUE`` (repeatable; values parsed as YAML by ``config.load``)."""
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help=help)
