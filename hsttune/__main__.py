"""``python -m hsttune``: the command line (:mod:`hsttune.show.cli`)."""

import sys

from hsttune.show.cli import main

sys.exit(main())
