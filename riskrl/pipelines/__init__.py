"""One plain function per command: options in, files out, progress lines through ``progress``.

``train`` / ``estimate_risk`` / ``run`` (``pipelines.train``), ``solve``, ``frontier``,
``tune_eta`` (``pipelines.tune``), ``report`` and ``reproduce`` (``make reproduce-figures``).
They raise ``riskrl.base.errors.RiskrlError`` subclasses for bad input; the CLI (Typer only)
parses options, calls one of them and maps those errors to exit codes.
"""
