"""``python -m riskrl``: the command line."""

import sys

from riskrl.cli import entry

sys.exit(entry())
