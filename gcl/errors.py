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


FAULT_ENV = "GCL_FAULT_POINT"  # a fault_point name: the process SIGKILLs itself there (tests only)
FAULT_AFTER_ENV = "GCL_FAULT_AFTER"  # how many times the process passes the point first (default 0)
FAULT_ONCE_ENV = "GCL_FAULT_ONCE"  # a file path: only the first process to create it is killed
_PASSED: dict[str, int] = {}


def fault_point(name: str) -> None:
    """Kill this process with SIGKILL here when ``$GCL_FAULT_POINT`` is ``name``, once it has passed
    here ``$GCL_FAULT_AFTER`` times; with ``$GCL_FAULT_ONCE`` set to a path, only the process that
    creates that file first. Crash-safety tests inject a kill -9 at a named step this way; unset,
    it does nothing."""
    import os

    if os.environ.get(FAULT_ENV) != name:
        return
    _PASSED[name] = _PASSED.get(name, 0) + 1
    if _PASSED[name] <= int(os.environ.get(FAULT_AFTER_ENV) or 0):
        return
    once = os.environ.get(FAULT_ONCE_ENV)
    if once:
        try:
            os.close(os.open(once, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        except FileExistsError:
            return
    import signal

    os.kill(os.getpid(), signal.SIGKILL)
