"""Errors that the CLI turns into one clear line and exit status 1."""

from __future__ import annotations


class UserError(Exception):
    """Bad input or a failed stage the user can act on: printed as one line, exit 1.

    The message should name the file, the episode and the field where they apply,
    e.g. ``demo.hdf5: episode demo_3: actions: contains NaN``.
    """
