"""riskrl certify's verdict: median episodes to the right verdict against the n a fixed-n
Clopper-Pearson test needs (delta 0.1, alpha 0.05, 1,000 seeded runs a margin; the numbers of
README's "Certify an agent" and docs/certify.md)."""

from __future__ import annotations

from benchmarks.common import Report
from tests.test_confseq import efficiency_rows


def run(report: Report) -> None:
    for m, p, med, q90, cp50, cp90, right, wrong in efficiency_rows():
        report.note(
            f"certify at P_fail - Delta = {m:+.3f} (p {p:.3f}): sequential median {med:,} episodes "
            f"(90th percentile {q90:,}), fixed-n Clopper-Pearson n {cp50:,} (power 0.5) / {cp90:,} "
            f"(power 0.9); right verdicts {right:.3f}, wrong {wrong:.3f}"
        )
