"""The commands whose options live beside ``riskrl/cli.py`` (at the 600-line limit of a module):
command name -> function, each registered by ``riskrl.cli`` with its error handling. A new such
command: a ``riskrl/cli_NAME.py`` module and one line here."""

from __future__ import annotations

from riskrl.cli_benchmark import benchmark
from riskrl.cli_certify import certify
from riskrl.cli_suite import suite

COMMANDS = {"benchmark": benchmark, "certify": certify, "suite": suite}
