"""``python -m hsttune``: the command line (:mod:`hsttune.show.cli`)."""

from hsttune.show.cli import run

run()
