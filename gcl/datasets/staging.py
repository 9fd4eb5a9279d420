"""Write a directory completely or not at all: build it in a temp dir beside it, then rename."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from gcl.errors import UserError


@contextmanager
def staged_directory(root: Path | str) -> Iterator[Path]:
    """Yield a not-yet-existing path to fill; on success it is renamed to ``root``.

    On any exception the staging area is removed and ``root`` is left untouched.
    """
    root = Path(root)
    if root.exists():
        raise UserError(f"{root}: output exists already")
    root.parent.mkdir(parents=True, exist_ok=True)
    area = Path(tempfile.mkdtemp(prefix=f".{root.name}.partial-", dir=root.parent))
    try:
        target = area / root.name
        yield target
        if not target.is_dir():
            raise RuntimeError(f"staging for {root} produced no directory")
        target.rename(root)
    finally:
        shutil.rmtree(area, ignore_errors=True)
