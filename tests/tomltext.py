"""A spec dict as TOML text, for tests that write spec files (tomllib reads only)."""

import json
import math
import re


def toml_dumps(data: dict) -> str:
    """A spec as TOML text: every table inline (enough for spec files)."""
    def key(k):
        return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k, ensure_ascii=False)

    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float) and not math.isfinite(v):
            return "nan" if math.isnan(v) else "inf" if v > 0 else "-inf"
        if isinstance(v, float):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return "{" + ", ".join(f"{key(k)} = {val(x)}" for k, x in v.items()) + "}"

    return "".join(f"{key(k)} = {val(v)}\n" for k, v in data.items())
