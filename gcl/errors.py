"""Errors that the CLI turns into one clear line and exit status 1."""

from __future__ import annotations


class UserError(Exception):
    """Bad input or a failed stage the user can act on: printed as one line, exit 1.

    The message should name the file, the episode and the field where they apply,
    e.g. ``demo.hdf5: episode demo_3: actions: contains NaN``.
    """


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread: it takes Ctrl-C's path (cleanup, one line), exit 143."""


_terminated = False


def terminate() -> None:
    """Record a SIGTERM and raise :class:`Terminated`. The record outlives the exception: raised inside
    a ``__del__`` or a garbage-collector callback, the exception is dropped by Python, and
    :func:`check_terminated` at each commit point raises it again."""
    global _terminated
    _terminated = True
    raise Terminated()


def check_terminated() -> None:
    """Raise :class:`Terminated` if a SIGTERM arrived: called before an output is committed, so a
    terminated process never leaves a finished artifact in place of the one it was asked to stop."""
    if _terminated:
        raise Terminated()


def clear_terminated() -> None:
    """Forget a recorded SIGTERM: the CLI's ``main`` returns, and a caller in the same process goes on."""
    global _terminated
    _terminated = False
