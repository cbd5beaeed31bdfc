"""The flight coefficients: a CSV table and a C header of the stored SOS realization.

Data in (:class:`hsttune.model.discrete.Realization`), text out.  The numbers
are the stored words (float32 by default) printed with enough digits to read
back bit-exactly (9 significant digits for float32, 17 for float64).
"""

from __future__ import annotations

import re

from hsttune.model.discrete import Realization

DIGITS = {"float32": 9, "float64": 17}


def coefficients_csv(r: Realization) -> str:
    """One row per cascade section: ``index,label,kind,b0,b1,b2,a0,a1,a2``."""
    d = DIGITS[r.implementation.word]
    rows = ["index,label,kind,b0,b1,b2,a0,a1,a2"]
    for i, s in enumerate(r.sections):
        rows.append(",".join([str(i), s.label, s.kind] + [f"{x:.{d}g}" for x in (*s.b, *s.a)]))
    return "\n".join(rows) + "\n"


def coefficients_header(r: Realization, name: str) -> str:
    """A C header declaring the cascade as ``{b0, b1, b2, a1, a2}`` per section."""
    im = r.implementation
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name).upper()
    ctype = "float" if im.word == "float32" else "double"
    suffix = "f" if im.word == "float32" else ""
    d = DIGITS[im.word]
    lines = [f"/* hsttune: K(z) of design '{name}' as flown: {len(r.sections)} second-order",
             f" * sections in cascade, sample time {r.sample_s:g} s, computational delay "
             f"{im.compute_delay_s:g} s,",
             f" * {im.method} mapping, derivative '{im.derivative}', {im.word} coefficients as "
             "stored.",
             " * Section i: y = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2) u; the gain",
             " * is folded into section 0.  Input: -theta (rad), output: the inertia-normalized",
             " * torque command (multiply by I = 77076 kg m^2 for N m), loop convention of "
             "eq. (7).",
             " */",
             f"#ifndef HSTTUNE_{ident}_H", f"#define HSTTUNE_{ident}_H", "",
             f"#define HSTTUNE_{ident}_SECTIONS {len(r.sections)}",
             f"#define HSTTUNE_{ident}_SAMPLE_S {r.sample_s!r}", "",
             f"static const {ctype} hsttune_{ident.lower()}_sos[{len(r.sections)}][5] = {{"]
    for s in r.sections:
        vals = ", ".join(f"{x:.{d}g}{suffix}" for x in (*s.b, s.a[1], s.a[2]))
        lines.append(f"    {{{vals}}},  /* {s.label} ({s.kind}) */")
    lines += ["};", "", f"#endif /* HSTTUNE_{ident}_H */", ""]
    return "\n".join(lines)
