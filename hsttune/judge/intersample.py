"""The sampled-data loop between samples: the output rows of the continuous plant at
instants inside each sample period, and the wheel torque held on them.

The simulations of :mod:`hsttune.judge.sampled` (the eq. (9) disturbance) and of
:mod:`hsttune.judge.sampledscenario` (a spec's [scenario]) evaluate the attitude and the
torque at ``N_PER_SAMPLE`` instants per 25 ms sample with these rows, from the sampled
states alone (the plant runs continuous between samples: exact, no fine integration).
"""

from __future__ import annotations

import numpy as np

from hsttune.model.linalg import expm


def intersample_rows(out: np.ndarray, mc: np.ndarray, p1: np.ndarray, hold: np.ndarray,
                     ku: np.ndarray, nq: int, offs: np.ndarray, tau: float) -> np.ndarray:
    """Rows ``r`` with ``r @ [z_k; q_k]`` = ``out @ z(kT + o)`` for each offset ``o`` in
    ``offs``, then ``u_k`` and the held ``u_{k-1}`` (z_k's last entry): the plant runs
    continuous between samples, ``z(kT + o) = expm(mc o) z_k`` before the delay ``tau``
    and ``expm(mc (o - tau)) z+`` after it, with ``z+ = hold p1 z_k + e_last u_k``
    (``u_k = ku @ [z_k; q_k]``).  What :func:`~hsttune.judge.timeresponse.orbit_outputs`
    evaluates, instead of every state of every sample."""
    nz = len(out)
    zero = np.zeros(nq)
    carry = (hold @ p1).T
    rows = []
    for o in offs:
        if o < tau:
            rows.append(np.concatenate([out @ expm(mc * o), zero]))
        else:
            w = out @ expm(mc * (o - tau))
            rows.append(np.concatenate([carry @ w, zero]) + ku * w[-1])
    held = np.zeros(nz + nq)
    held[nz - 1] = 1.0
    return np.vstack(rows + [ku, held])


def held_torque(y: np.ndarray, offs: np.ndarray, tau: float) -> np.ndarray:
    """The torque on the 5 ms grid from :func:`intersample_rows`' outputs ``y``: the held
    ``u_{k-1}`` before the delay ``tau``, ``u_k`` after it."""
    n = len(offs)
    return np.column_stack([y[:, n + 1] if o < tau else y[:, n] for o in offs]).ravel()
