"""The one exception type that the command line turns into a single line and exit code 2."""

import argparse
import signal

# The signals that stop a run at a checkpoint, and the exit status of a process each one stopped:
# 128 + the signal number, as a shell reports it (`minirl train`, and a sweep stopped by one).
STOP_SIGNALS = {signal.SIGINT: 130, signal.SIGTERM: 143}


class UserError(Exception):
    """Bad input from the user: an unknown algorithm, a bad value, a corrupt file.

    The CLI prints ``minirl: error: <message>`` and exits with status 2, writing nothing.
    """


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type name if it has none), for one-line errors."""
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


def require(condition: bool, message: str) -> None:
    """Raise `UserError(message)` unless `condition` holds (used to validate configs)."""
    if not condition:
        raise UserError(message)


class Diverged(Exception):
    """A loss or a parameter became NaN or infinite; the last good checkpoint is kept."""


class Interrupted(Exception):
    """Ctrl-C (SIGINT) arrived; raised at the next safe point between two environment steps."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a bad option raises `UserError`: one line and exit code 2, as everywhere."""

    def error(self, message):
        raise UserError(message)
