"""hsttune: fixed-structure controller tuning for the HST pitch-axis redesign.

``load_spec`` and ``tune`` are imported lazily so that the analysis layer
(``hsttune.judge.analysis``, ``hsttune.judge.validate``) stays free of casadi.
"""

import os

# The judge's linear algebra is on small matrices (20-40 states, 2x2 blocks), where
# OpenBLAS threads cost more than they give: the flown check of the classical design
# took 0.06 s single-threaded against 0.12-0.33 s with the default threads on 2 busy
# cores (measured side by side).  Only a default: set before numpy is imported, and a
# user's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
__all__ = ["load_spec", "tune"]


def load_spec(path):
    """Read and validate a spec TOML file (see :mod:`hsttune.spec.specfile`)."""
    from hsttune.spec.specfile import load_spec as _load

    return _load(path)


def tune(spec, seed=None, plant=None, unstable_poles=None, integrators=None, **kwargs):
    """Tune a spec (see :func:`hsttune.solve.tuner.tune`).

    ``spec``: a :class:`~hsttune.spec.specfile.Spec` or the path of a spec file.
    ``plant``: tune on this plant instead of the spec's ``[plant]``: a python-control
    ``TransferFunction``, ``StateSpace`` or ``FrequencyResponseData`` (SISO, continuous;
    the disturbance enters where u does), or a plant of :mod:`hsttune.model.lti`.
    The result's ``to_control()`` is the tuned controller as a python-control object.
    ``unstable_poles``, ``integrators``: an FRD's open-loop RHP poles and poles at s = 0,
    which the data cannot show; without them the spec's own frd ``[plant]``'s are taken,
    and an FRD is refused when neither states them (for a state space: checked).
    """
    from hsttune.solve.tuner import tune as _tune
    from hsttune.spec.replant import with_plant
    from hsttune.spec.specfile import Spec, load_spec as _load

    if not isinstance(spec, Spec):
        spec = _load(spec)
    if plant is not None:
        spec = with_plant(spec, plant, unstable_poles=unstable_poles, integrators=integrators)
    elif unstable_poles is not None or integrators is not None:
        raise TypeError("unstable_poles / integrators describe the plant= argument")
    return _tune(spec, seed=seed, **kwargs)
