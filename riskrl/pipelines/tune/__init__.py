"""`riskrl tune-eta`: from a failure threshold Delta to a learned policy with a certificate.

Problem 1 of the paper asks for the best travel return subject to ``P_fail <= Delta``; the
learners solve Problem 2 (the Lagrangian, eq. 8) for a given eta. This package searches eta with
the experiment's own learner (the world's ``train``, all seeds in parallel) and certifies the
result with rollouts that no search decision has seen: ``search`` (the eta search),
``certificate`` (validation bounds, the mixture), ``output`` (tune.csv, certificate.json, the
policy directories, terminal lines) and ``pipeline`` (``tune``, and the command ``tune_eta``).

**The event certified.** Here P_fail is the probability that an episode from I does *not* reach a
goal within ``risk.max_steps`` steps: a failure and a timeout (the step cap) both count as a
failure. That is conservative: it bounds the capped failure probability (the Monte Carlo event of
``estimate-risk``) and the uncapped one too, since an episode that fails after the cap is a
timeout within it.

**Search** (decisions use only training, stream ``PHASE_TRAIN``, and search-time rollouts, stream
``PHASE_SEARCH``). For each eta tried every seed is trained and its greedy policy rolled out
``episodes`` times; a seed *meets* Delta when its one-sided Clopper-Pearson bound, at the
per-policy level of the certificate below, is <= Delta, and eta is *feasible* when some seed
meets it. (1) eta = 0: if feasible, done. (2) Bracket: eta_first, eta_first * growth, ... (the
last clipped to eta_max) until feasible. (3) Bisection at the geometric midpoint of the largest
infeasible eta ``lo`` and the smallest feasible ``hi`` until ``hi - lo <= rel_tol * max(hi,
eta_first)``. The optimal P_fail is non-increasing in eta but piecewise constant, so the answer
is an interval: ``[lo, hi]`` brackets the breakpoint where the learned policies switch, and the
result states what changes across it (start actions, P_fail; for grids the exact breakpoints
inside it).

**Certificate** (stream ``PHASE_VALIDATE``, never used by the search). The candidates are fixed by
the search alone: every (non-diverged) seed's policy at ``hi`` and at the next larger feasible eta
tried, and with ``mixture`` also at ``lo`` (if no eta is feasible: the seeds of the eta whose best
search bound was smallest). With K candidates, each is rolled out ``episodes`` fresh times and
bounded by Clopper-Pearson at level ``1 - (1 - confidence) / K`` (Bonferroni). By the union bound
all K bounds hold together with probability >= confidence, so every choice made afterwards from
the validation data -- the best validation travel return among the certified candidates, or a
mixture -- keeps the stated confidence. Seeds are separate policies; the result counts how many
are certified.

**Mixture.** Per-episode randomisation: the safer candidate ``a`` with probability ``q``, the
riskier ``b`` with ``1 - q``. Its P_fail ``q p_a + (1 - q) p_b`` is linear in q and at most ``q U_a
+ (1 - q) U_b`` on the same event on which all K bounds hold, so the mixture with the smallest q
for which that is <= Delta is certified at the same confidence without further rollouts (a union
bound over the two policies' validation counts). We take the pair and q that maximise the
estimated travel return ``q J_a + (1 - q) J_b``. This is the learned counterpart of the exact LP
optimum (``exact.lp``), which randomises in one state.

**Budget.** Counted in episodes: training (seeds x ``train.episodes`` per eta tried) plus rollouts
(search and validation). The validation rollouts are reserved up front; the search stops when the
next eta would not fit.
"""

from __future__ import annotations

from riskrl.pipelines.tune.certificate import Candidate, Mixture, TuneResult, best_mixture
from riskrl.pipelines.tune.output import (
    CERTIFICATE_JSON,
    MIX_RISKY_DIR,
    MIX_SAFE_DIR,
    POLICY_DIR,
    TUNE_CSV,
    TUNE_PNG,
    certificate_dict,
    infeasible_line,
    summary_lines,
    trace_frame,
)
from riskrl.pipelines.tune.pipeline import tune, tune_eta
from riskrl.pipelines.tune.search import TuneError, TuneSettings, eta_experiment, rollouts

__all__ = [
    "CERTIFICATE_JSON",
    "MIX_RISKY_DIR",
    "MIX_SAFE_DIR",
    "POLICY_DIR",
    "TUNE_CSV",
    "TUNE_PNG",
    "Candidate",
    "Mixture",
    "TuneError",
    "TuneResult",
    "TuneSettings",
    "best_mixture",
    "certificate_dict",
    "eta_experiment",
    "infeasible_line",
    "rollouts",
    "summary_lines",
    "trace_frame",
    "tune",
    "tune_eta",
]
