"""The direct form of a realization, and what rounding its denominator does.

A cascade of second-order sections keeps its poles where the stored coefficients put
them; the expanded direct form of the same K(z) may not (a pole of a high-order
polynomial moves by far more than its coefficients' rounding).  The flown check warns
(:func:`direct_form_warning`) so that nobody flies the expanded form.
"""

from __future__ import annotations

import numpy as np

from hsttune.model.discrete import WORDS, Realization, poly_mul

DIRECT_FORM_REL = 1e-3  # direct_form_warning: largest tolerated relative pole move


def direct_form(realization: Realization) -> tuple[np.ndarray, np.ndarray]:
    """Expanded ``(b, a)`` in ascending powers of z^-1 (scipy.signal.lfilter's convention)."""
    b = poly_mul(*[np.asarray(s.b) for s in realization.sections])
    a = poly_mul(*[np.asarray(s.a) for s in realization.sections])
    return np.trim_zeros(b, "b"), np.trim_zeros(a, "b")


def _match(ref: np.ndarray, mov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return assignment(np.abs(ref[:, None] - mov[None, :]))


def assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least-cost perfect matching of a square cost matrix's rows and columns:
    ``(rows, cols)`` as ``scipy.optimize.linear_sum_assignment`` returns them (rows in
    order; tested against it).  The Hungarian method with potentials (shortest
    augmenting paths), O(n^3); here instead of scipy's because importing
    :mod:`scipy.optimize` cost the first flown check of a process 0.43 s (a K(z) has
    about a dozen poles)."""
    c = np.asarray(cost, dtype=float)
    n = c.shape[0]
    if c.shape != (n, n):
        raise ValueError(f"assignment: a square cost matrix is needed, not {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("assignment: the costs must be finite")
    u, v = np.zeros(n + 1), np.zeros(n + 1)  # potentials of rows and columns (1-based)
    match = np.zeros(n + 1, dtype=int)  # match[j]: the row assigned to column j (0: none)
    way = np.zeros(n + 1, dtype=int)
    for i in range(1, n + 1):
        match[0], j0 = i, 0
        dist = np.full(n + 1, np.inf)
        used = np.zeros(n + 1, dtype=bool)
        while True:  # grow the alternating tree from row i until a free column
            used[j0] = True
            i0 = match[j0]
            free = ~used[1:]
            red = c[i0 - 1] - u[i0] - v[1:]  # reduced costs from row i0
            better = free & (red < dist[1:])
            dist[1:][better] = red[better]
            way[1:][better] = j0
            cand = np.where(free, dist[1:], np.inf)
            j1 = int(np.argmin(cand)) + 1
            delta = cand[j1 - 1]
            u[match[used]] += delta
            v[used] -= delta
            dist[1:][free] -= delta
            j0 = j1
            if match[j0] == 0:
                break
        while j0:  # augment along the path
            j1 = way[j0]
            match[j0] = match[j1]
            j0 = j1
    cols = np.empty(n, dtype=int)
    cols[match[1:] - 1] = np.arange(n)
    return np.arange(n), cols


def pole_moves(reference: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """Relative move of each reference pole to its partner among ``moved``, in the
    s-plane: ``|ln z' - ln z| / max(|ln z|, 0.001 pi)`` (|dz| where z = 0)."""
    ref, mov = np.asarray(reference, complex), np.asarray(moved, complex)
    out = np.empty(len(ref))
    for a, b in zip(*_match(ref, mov)):
        if abs(ref[a]) < 1e-9 or abs(mov[b]) < 1e-9:
            out[a] = abs(mov[b] - ref[a])
        else:
            lr, lm = np.log(ref[a]), np.log(mov[b])
            out[a] = abs(lm - lr) / max(abs(lr), 1e-3 * np.pi)
    return out


def direct_form_warning(realization: Realization, word: str = "float32") -> str:
    """A message when the direct-form denominator, rounded to ``word``, moves a pole of
    K(z) by more than 1e-3 relative (:func:`pole_moves`), takes a pole from inside to on
    or outside the unit circle, or moves a unit-circle pole outward (|z| > 1 + 1e-6:
    a growth time above T/1e-6 = 7 h is below np.roots's own accuracy); else ""."""
    _, a = direct_form(realization)
    ar = np.array([float(WORDS[word](x)) for x in a])
    ref, moved = realization.poles_z(), np.roots(ar)
    ref, moved = ref[np.abs(ref) > 0], moved[np.abs(moved) > 0]
    if len(moved) != len(ref):
        return f"direct form in {word}: {len(ref)} poles became {len(moved)}"
    rel = pole_moves(ref, moved)
    out = [(abs(ref[i]) < 1 - 1e-12 and abs(moved[j]) >= 1) or abs(moved[j]) > 1 + 1e-6
           for i, j in zip(*_match(ref, moved))]
    msgs = [f"moves a pole by {rel.max():.2g} relative (> {DIRECT_FORM_REL:g})"] * int(
        rel.max() > DIRECT_FORM_REL) + [f"puts {sum(out)} pole(s) on or outside the unit circle "
                                        f"(max |z| = {np.abs(moved).max():.9f})"] * any(out)
    return (f"direct form of order {len(a) - 1} in {word}: rounding the denominator "
            + " and ".join(msgs) + "; implement the cascade (or parallel) form") if msgs else ""
