"""Reproductions of published experiments (``fluorosim reproduce NAME``).

Each reproduction module has three steps, so that an estimator or a quality level changes one place only:
``build_cases`` (the scenes), ``run_cases`` (simulate them) and ``write_outputs`` (figures, summary, report), tied
together by ``reproduce``.
"""

REPRODUCTIONS = ("abdellah2017",)
"""Names accepted by ``fluorosim reproduce``."""
