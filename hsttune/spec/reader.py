"""The one strict reader of every TOML file hsttune reads (specs, synthesis specs, sweeps).

Every error is one line ``FILE: KEY: what is wrong (expected ...)``; unknown
keys suggest the nearest valid one.  Files are read bounded: a regular file
of at most :data:`MAX_SPEC_BYTES`, UTF-8 text.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import os
import stat
from pathlib import Path
from typing import Any

MAX_SPEC_BYTES = 1 << 20  # a spec is a few kB; 1 MiB bounds a mistaken /dev/zero or log file


class SpecError(ValueError):
    """A spec problem, already formatted as one line."""



def text_hash(text: str) -> str:
    """sha256 of a text (hex), as recorded in design.json."""
    return hashlib.sha256(text.encode()).hexdigest()


def read_bytes(path: str | Path, what: str = "a TOML spec file",
               limit: int = MAX_SPEC_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (else :class:`SpecError`).

    A FIFO, a device or a directory is refused before it is opened for
    reading, so reading never blocks or runs unbounded.
    """
    p = str(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise SpecError(f"{p}: (file): not found (expected {what})") from None
    except OSError as e:
        raise SpecError(f"{p}: (file): cannot be read ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise SpecError(f"{p}: (file): is not a regular file (expected {what})")
    try:
        with open(path, "rb") as f:
            raw = f.read(limit + 1)
    except OSError as e:
        raise SpecError(f"{p}: (file): cannot be read ({e.strerror})") from None
    if len(raw) > limit:
        raise SpecError(f"{p}: (file): is larger than {limit // 1024} KiB "
                        f"(expected {what})")
    return raw


def read_text(path: str | Path, what: str = "a TOML spec file") -> str:
    """The UTF-8 text of a regular file of at most ``MAX_SPEC_BYTES`` (else :class:`SpecError`)."""
    raw = read_bytes(path, what)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError(f"{path}: (file): not UTF-8 text (expected {what})") from None


# --------------------------------------------------------------------------
# a strict reader
# --------------------------------------------------------------------------

class Reader:
    """Strict access to a parsed TOML table: every problem is one ``FILE: KEY: ...`` line."""

    def __init__(self, path: str):
        self.path = path

    def fail(self, key: str, msg: str) -> SpecError:
        if not key.isprintable():  # quoted TOML keys may hold newlines: keep one line
            key = key.encode("unicode_escape").decode("ascii")
        return SpecError(f"{self.path}: {key}: {msg}")

    def check_keys(self, table: dict, allowed: set[str], where: str) -> None:
        for k in table:
            if k not in allowed:
                near = difflib.get_close_matches(k, sorted(allowed), n=1)
                hint = (f"did you mean '{near[0]}'?" if near
                        else f"expected one of {', '.join(sorted(allowed))}")
                raise self.fail(f"{where}{k}", f"unknown key ({hint})")

    def table(self, d: dict, key: str, where: str, required: bool = False) -> dict:
        if key not in d:
            if required:
                raise self.fail(where + key, "missing (expected a table)")
            return {}
        v = d[key]
        if not isinstance(v, dict):
            raise self.fail(where + key, f"is a {type(v).__name__} (expected a table)")
        return v

    def num(self, d: dict, key: str, where: str, default: Any = None, *, positive=False,
            integer=False, lo=None, hi=None, below=None, why: str = "") -> Any:
        """A number; ``lo``/``hi`` bound it, ``why`` says what lies beyond them."""
        if key not in d:
            if default is None:
                raise self.fail(where + key, "missing (expected a number)")
            return default
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where + key,
                            f"is {v!r} (expected {'an integer' if integer else 'a number'})")
        if integer and not isinstance(v, int):
            raise self.fail(where + key, f"is {v!r} (expected an integer)")
        try:
            float(v)
        except OverflowError:
            raise self.fail(where + key, "is too large (expected a finite number)") from None
        if not math.isfinite(v):
            raise self.fail(where + key, f"is {v!r} (expected a finite number)")
        if positive and v <= 0:
            raise self.fail(where + key, f"is {v!r} (expected a positive number)")
        reason = f": {why}" if why else ""
        if lo is not None and v < lo:
            raise self.fail(where + key, f"is {v!r} (expected >= {lo}{reason})")
        if hi is not None and v > hi:
            raise self.fail(where + key, f"is {v!r} (expected <= {hi}{reason})")
        if below is not None and v >= below:
            raise self.fail(where + key, f"{v:g} Hz is at or above the {below:g} Hz Nyquist "
                                         "frequency (expected below it)")
        return int(v) if integer else float(v)

    def string(self, d: dict, key: str, where: str, default: str | None = None,
               choices=None) -> str:
        if key not in d:
            if default is None:
                raise self.fail(where + key, "missing (expected a string)")
            return default
        v = d[key]
        if not isinstance(v, str):
            raise self.fail(where + key, f"is {v!r} (expected a string)")
        if choices is not None and v not in choices:
            raise self.fail(where + key, f"is {v!r} (expected one of {', '.join(choices)})")
        return v

    def boolean(self, d: dict, key: str, where: str, default: bool) -> bool:
        v = d.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(where + key, f"is {v!r} (expected true or false)")
        return v

    def numlist(self, d: dict, key: str, where: str, n: int | None = None,
                positive: bool = True) -> tuple[float, ...]:
        v = d.get(key)
        if v is None:
            raise self.fail(where + key, "missing (expected a list of numbers)")
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v]
        if not isinstance(v, list) or not v:
            raise self.fail(where + key, f"is {v!r} (expected a non-empty list of numbers)")
        out = tuple(self.num({key: x}, key, where, positive=positive) for x in v)
        if n is not None and len(out) != n:
            raise self.fail(where + key, f"has {len(out)} numbers (expected {n})")
        return out


