"""Writing results atomically: nothing is lost on failure or interruption.

A results folder is built in a temporary sibling and swapped into place only
when complete; an existing folder survives any failure before the swap.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


@contextmanager
def atomic_dir(target: Path, keep: tuple[str, ...] = ()) -> Iterator[Path]:
    """Yield a fresh temporary folder; on success it replaces ``target``.

    ``keep``: entries of an existing ``target`` that the writer does not own
    (e.g. ``pareto/`` beside a tuned design) and that are carried over.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{target.name}-", dir=target.parent))
    tmp.chmod(0o755)  # mkdtemp makes it owner-only; results are for everyone to read
    old = target.parent / f".tmp-old-{target.name}-{os.getpid()}"
    try:
        yield tmp
        for name in keep:
            src = target / name
            if src.is_dir() and not (tmp / name).exists():
                shutil.copytree(src, tmp / name)
        if target.exists():
            os.replace(target, old)
        os.replace(tmp, target)
    except BaseException:
        if old.exists() and not target.exists():
            os.replace(old, target)  # interrupted mid-swap: put the old folder back
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)


def write_json(path: Path, data: object) -> None:
    Path(path).write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
