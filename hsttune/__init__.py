"""hsttune: fixed-structure controller tuning for the HST pitch-axis redesign.

``load_spec`` and ``tune`` are imported lazily so that the analysis layer
(``hsttune.judge.analysis``, ``hsttune.judge.validate``) stays free of casadi.
"""

__version__ = "0.1.0"
__all__ = ["load_spec", "tune"]


def load_spec(path):
    """Read and validate a spec TOML file (see :mod:`hsttune.spec.specfile`)."""
    from hsttune.spec.specfile import load_spec as _load

    return _load(path)


def tune(spec, seed=None, **kwargs):
    """Tune a spec (see :func:`hsttune.solve.tuner.tune`)."""
    from hsttune.solve.tuner import tune as _tune

    return _tune(spec, seed=seed, **kwargs)
