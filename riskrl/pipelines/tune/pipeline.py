"""`tune-eta`, the whole command: search, certify, choose, add the reference, write."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from riskrl import io
from riskrl.base.config import Experiment, load_experiment
from riskrl.base.errors import BadInput
from riskrl.pipelines.common import default_out, guard_memory, quiet
from riskrl.pipelines.tune.certificate import (
    Candidate,
    Mixture,
    TuneResult,
    best_mixture,
    candidate_trials,
    certify,
)
from riskrl.pipelines.tune.output import summary_lines, write_tune
from riskrl.pipelines.tune.search import (
    Progress,
    Trial,
    TuneError,
    TuneSettings,
    Usage,
    search_eta,
    summary_of,
)
from riskrl.worlds import TuneReference, World, world_of


def _bracket_text(
    trials: list[Trial], lo: int | None, hi: int | None, breakpoints: list[float] | None
) -> str:
    if hi is None:
        safest = trials[candidate_trials(trials, lo, hi, False)[0]]
        return "no eta tried met Delta on the search set; certified the seeds of the safest, " + summary_of(
            safest
        )
    if lo is None:
        return f"eta = 0 is feasible: {summary_of(trials[hi])}"
    a, b = trials[lo], trials[hi]
    text = f"bracket [{a.eta:.6g}, {b.eta:.6g}]: below, {summary_of(a)}; above, {summary_of(b)}"
    if breakpoints is not None:
        inside = [x for x in breakpoints if a.eta <= x <= b.eta]
        if inside:
            text += "; exact breakpoint(s) inside: " + ", ".join(f"{x:.6f}" for x in inside)
        else:
            text += "; no exact breakpoint inside (the learned switch is not the optimal one)"
    return text


def _reference_values(res: TuneResult, ref: TuneReference) -> dict[str, Any]:
    """certificate.json's reference: the world's summary plus, where each candidate has exact
    values, those of the chosen policy (and mixture) and their gaps to the optimum."""
    out = dict(ref.summary)

    def values(c: Candidate) -> dict[str, float] | None:
        ex = res.trials[c.trial].exact
        return None if not ex else {name: float(v[c.row]) for name, v in ex.items()}

    optimum = out.get("optimum_travel_return")
    best_eta_policy = out.get("best_eta_policy_travel_return")
    if res.chosen is not None and (v := values(res.candidates[res.chosen])) is not None:
        out["chosen"] = v
        if optimum is not None:
            v["gap_to_optimum"] = optimum - v["travel_return_exact"]
        if best_eta_policy is not None:
            v["gap_to_best_eta_policy"] = best_eta_policy - v["travel_return_exact"]
    if res.mixture is not None:
        m = res.mixture
        va, vb = values(res.candidates[m.safe]), values(res.candidates[m.risky])
        if va is not None and vb is not None:
            mix = {name: m.q * va[name] + (1.0 - m.q) * vb[name] for name in va}
            if optimum is not None:
                mix["gap_to_optimum"] = optimum - mix["travel_return_exact"]
            out["mixture"] = mix
    return out


def tune(
    exp: Experiment, settings: TuneSettings, progress: Progress = quiet, world: World | None = None
) -> TuneResult:
    """Search eta, certify, choose (``riskrl.pipelines.tune``) in one world (``world``: the
    experiment's, built here if not given; a world of the same model, rewards and risk section
    serves too: training and streams follow ``exp.train``). Raises TuneError on bad settings."""
    settings.check()
    world = world_of(exp) if world is None else world
    t0 = time.perf_counter()
    episodes = int(settings.episodes or exp.risk.mc_episodes)
    if episodes <= 0:
        raise TuneError("risk.mc_episodes is 0: tune-eta needs rollouts (--set risk.mc_episodes=N)")
    n_seeds = exp.train.seeds
    alpha = 1.0 - settings.confidence
    k_max = n_seeds * (3 if settings.mixture else 2)
    search_level = 1.0 - alpha / k_max
    usage = Usage(settings.budget)
    reserve = k_max * episodes
    tr = exp.train
    trials, lo, hi, why = search_eta(world, settings, episodes, search_level, usage, reserve, progress, tr)
    progress(f"tune: search stopped: {why}")
    which = candidate_trials(trials, lo, hi, settings.mixture)
    candidates, level = certify(world, trials, which, episodes, settings.confidence, settings.delta, tr.seed)
    usage.validation_rollouts += sum(c.episodes for c in candidates)
    ok = [i for i, c in enumerate(candidates) if c.certified]
    chosen = max(ok, key=lambda i: candidates[i].travel_return) if ok else None
    mixture = None
    if settings.mixture and chosen is not None:
        upper = np.array([c.upper for c in candidates])
        travel = np.array([c.travel_return for c in candidates])
        best = best_mixture(upper, travel, settings.delta)
        if best is not None and best[3] > candidates[chosen].travel_return:
            a, b, q, value = best
            ca, cb = candidates[a], candidates[b]
            mixture = Mixture(
                a, b, q, q * ca.upper + (1 - q) * cb.upper, q * ca.p_fail + (1 - q) * cb.p_fail, value
            )
    res = TuneResult(
        settings=settings,
        episodes=episodes,
        trials=trials,
        lo=lo,
        hi=hi,
        candidates=candidates,
        per_policy_confidence=level,
        chosen=chosen,
        mixture=mixture,
        usage=usage,
        stop_reason=why,
        seconds=0.0,
    )
    res.reference_kind = world.reference_kind
    breakpoints = None
    if settings.exact:
        eta_top = max(settings.eta_max, max(t.eta for t in trials), 1.0)
        ref = world.tune_reference(settings.delta, eta_top, progress)
        res.reference, res.exact, breakpoints = ref.table, _reference_values(res, ref), ref.breakpoints
    res.bracket_text = _bracket_text(trials, lo, hi, breakpoints)
    if settings.mixture and chosen is not None and mixture is None:
        res.notes.append("mixture: no certified mixture beats the best deterministic policy (q = 1)")
    res.seconds = time.perf_counter() - t0
    return res


def tune_eta(
    experiment: Path,
    settings: TuneSettings,
    out: Path | None = None,
    overrides: list[str] = (),
    force: bool = False,
    progress: Progress = quiet,
    memory_check: bool = True,
) -> tuple[Path, TuneResult]:
    """Search eta, certify, write the tune directory (also when infeasible: the trace is kept).

    Returns the directory and the result; ``result.feasible`` says whether a policy was
    certified (the CLI exits with code 3 when not).
    """
    try:
        settings.check()
    except TuneError as e:
        raise BadInput(str(e)) from None
    exp = given = load_experiment(experiment, list(overrides))
    if exp.constraint is not None:
        progress("tune-eta: the experiment's constraint section is not used: tune-eta searches one fixed eta")
        exp = exp.model_copy(update={"constraint": None})
    world = world_of(exp)
    guard_memory(world, train=True, risk=False, check=memory_check, n_etas=1)
    out = out or default_out(f"{exp.name}-tune-{settings.delta:g}")
    with io.staged_dir(out, force) as tmp:
        res = tune(exp, settings, progress=progress, world=world)
        write_tune(tmp, world, res, record=given)  # config.yaml: loadable as given
    for line in summary_lines(res):
        progress(line)
    progress(f"wrote {out}")
    return out, res
