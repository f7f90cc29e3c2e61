"""What every user command of triflex shares: its lines of output and its argument parser."""

from __future__ import annotations

import argparse
import sys

__all__ = ['say', 'Parser']


def say(text: str, err: bool = False) -> None:
    """Print one line of a command's output at once (stderr with ``err``)."""
    print(text, file=sys.stderr if err else sys.stdout, flush=True)


class Parser(argparse.ArgumentParser):
    """Parse a command's arguments, refusing bad ones in one line on stderr.

    An argument parser whose refusal is one line on stderr, exit status 2, naming the
    command's ``--help`` (its ``prog``: ``scripts/run.sh`` ...).
    """

    def error(self, message):
        self.exit(2, f'[triflex] error: {message} ({self.prog} --help lists the options)\n')
