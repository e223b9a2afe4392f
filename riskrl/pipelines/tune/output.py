"""`tune-eta`, part 3: what it writes and prints (tune.csv, certificate.json, tune.png, the
policy directories, the terminal lines).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from riskrl import io
from riskrl.algorithms.common import OUTCOME_TIMEOUT
from riskrl.base.config import Experiment
from riskrl.base.files import CERTIFICATE_JSON, TUNE_CSV, TUNE_PNG
from riskrl.pipelines.tune.certificate import EVENT, Candidate, TuneResult
from riskrl.pipelines.tune.search import eta_experiment, failures, start_action_names
from riskrl.report.tune_plots import write_tune_figure
from riskrl.worlds import World, world_of

POLICY_DIR = "policy"  # the certified deterministic policy
MIX_SAFE_DIR = "mixture-safe"  # the mixture's safe policy, when it is not the one in policy/
MIX_RISKY_DIR = "mixture-risky"


# --------------------------------------------------------------------------------------------
# Tables


def trace_frame(exp: Experiment, res: TuneResult) -> pd.DataFrame:
    """tune.csv: one row per (eta tried, seed), in the order tried, with validation columns."""
    cand = {(c.trial, c.row): (i, c) for i, c in enumerate(res.candidates)}
    rows = []
    for t in res.trials:
        starts = start_action_names(t.trained)
        for r, seed in enumerate(t.seeds):
            row: dict[str, Any] = {
                "step": t.step,
                "stage": t.stage,
                "eta": t.eta,
                "seed": int(seed),
                "start_action": starts[r],
                "diverged": bool(t.trained.diverged[r]),
                "search_episodes": int(t.search.episodes[r]),
                "search_failures": int(failures(t.search)[r]),
                "search_timeouts": int(t.search.counts[r, OUTCOME_TIMEOUT]),
                "p_fail_search": t.p_fail[r],
                "p_fail_search_upper": t.upper[r],
                "travel_return_search": t.travel[r],
                "meets_delta_search": bool(t.meets[r]),
                "eta_feasible": t.feasible,
                "decision": t.decision,
                "bracket": "lo" if t.step == res.lo else "hi" if t.step == res.hi else "",
            }
            i, c = cand.get((t.step, r), (None, None))
            row.update(
                candidate=c is not None,
                val_episodes=c.episodes if c else None,
                val_failures=c.failures if c else None,
                val_unsafe=c.unsafe if c else None,
                val_timeouts=c.timeouts if c else None,
                p_fail_val=c.p_fail if c else None,
                p_fail_val_upper=c.upper if c else None,
                travel_return_val=c.travel_return if c else None,
                certified=c.certified if c else False,
                chosen=i is not None and i == res.chosen,
            )
            if t.exact is not None:
                row.update({name: float(v[r]) for name, v in t.exact.items()})
            rows.append(row)
    df = pd.DataFrame(rows)
    for col in ("val_episodes", "val_failures", "val_unsafe", "val_timeouts"):
        df[col] = df[col].astype("Int64")
    return df


def _candidate_dict(c: Candidate) -> dict[str, Any]:
    return {
        "eta": c.eta,
        "seed": c.seed,
        "episodes": c.episodes,
        "failures": c.failures,
        "unsafe": c.unsafe,
        "timeouts": c.timeouts,
        "p_fail": c.p_fail,
        "upper_bound": c.upper,
        "travel_return": c.travel_return,
    }


def certificate_dict(exp: Experiment, res: TuneResult) -> dict[str, Any]:
    """certificate.json."""
    s = res.settings
    trials = res.trials
    cert: dict[str, Any] = {
        "experiment": exp.name,
        "delta": s.delta,
        "confidence": s.confidence,
        "feasible": res.feasible,
        "event": EVENT,
        "bound": "one-sided Clopper-Pearson upper bound on the validation set (stream PHASE_VALIDATE, "
        "never used for a search decision)",
        "multiple_testing": (
            f"Bonferroni over the {len(res.candidates)} candidate policies (every seed at the candidate "
            f"etas, fixed by the search): each bound at level {res.per_policy_confidence:.6g}, so all hold "
            f"together with probability >= {s.confidence:g} and the pick (and mixture) keeps it"
        ),
        "per_policy_confidence": res.per_policy_confidence,
        "episodes_per_policy": res.episodes,
        "candidate_etas": sorted({c.eta for c in res.candidates}),
        "seeds_certified": res.n_certified,
        "candidates": len(res.candidates),
        "chosen": None,
        "bracket": {
            "eta_low": trials[res.lo].eta if res.lo is not None else None,
            "eta_high": trials[res.hi].eta if res.hi is not None else None,
            "text": res.bracket_text,
        },
        "search_stopped": res.stop_reason,
        "usage": {
            "budget": s.budget,
            "trainings": res.usage.trainings,
            "training_episodes": res.usage.training_episodes,
            "search_rollouts": res.usage.search_rollouts,
            "validation_rollouts": res.usage.validation_rollouts,
            "total_episodes": res.usage.total,
        },
        "seconds": round(res.seconds, 3),
        "notes": res.notes,
    }
    if res.hi is not None:
        t = trials[res.hi]
        cert["seeds_certified_at_eta_high"] = sum(c.certified for c in res.candidates if c.trial == res.hi)
        cert["seeds_at_eta_high"] = len(t.seeds)
    if res.chosen is not None:
        c = res.candidates[res.chosen]
        cert["chosen"] = _candidate_dict(c) | {
            "start_action": str(_start(exp, res, c)),
            "policy_dir": POLICY_DIR,
        }
    else:
        best = res.best_upper
        cert["smallest_certified_p_fail"] = _candidate_dict(best) if best else None
    if s.mixture:
        m = res.mixture
        if m is not None:
            a, b = res.candidates[m.safe], res.candidates[m.risky]
            cert["mixture"] = {
                "q_safe": m.q,
                "safe": _candidate_dict(a),
                "risky": _candidate_dict(b),
                "upper_bound": m.upper,
                "p_fail": m.p_fail,
                "travel_return": m.travel_return,
                "how": "per episode: run the safe policy with probability q_safe, else the risky one; "
                "bound q U_safe + (1 - q) U_risky (union bound on the same Bonferroni family)",
                "policy_dirs": {
                    "safe": POLICY_DIR if m.safe == res.chosen else MIX_SAFE_DIR,
                    "risky": MIX_RISKY_DIR,
                },
            }
        else:
            cert["mixture"] = None
    if res.exact is not None:
        cert[res.reference_kind.certificate_key] = res.exact
    return cert


def _start(exp: Experiment, res: TuneResult, c: Candidate) -> str:
    return str(start_action_names(res.trials[c.trial].trained)[c.row])


def summary_lines(res: TuneResult) -> list[str]:
    """A few lines for the terminal."""
    s, u = res.settings, res.usage
    lines = [
        f"{u.trainings} trainings ({u.training_episodes:,} episodes), {u.rollouts:,} rollouts "
        f"({u.search_rollouts:,} search + {u.validation_rollouts:,} validation); {res.seconds:.1f} s",
        res.bracket_text,
    ]
    if res.chosen is not None:
        c = res.candidates[res.chosen]
        lines.append(
            f"certified: eta {c.eta:.6g}, seed {c.seed}: {c.failures}/{c.episodes} episodes failed, "
            f"P_fail <= {c.upper:.4f} at {s.confidence:g} (Bonferroni over {len(res.candidates)}), "
            f"travel return {c.travel_return:.4f}; {res.n_certified}/{len(res.candidates)} candidate "
            "policies certified"
        )
    if res.mixture is not None:
        m = res.mixture
        a, b = res.candidates[m.safe], res.candidates[m.risky]
        lines.append(
            f"mixture: q = {m.q:.4f} x (eta {a.eta:.6g}, seed {a.seed}) + {1 - m.q:.4f} x "
            f"(eta {b.eta:.6g}, seed {b.seed}): P_fail <= {m.upper:.4f}, travel return {m.travel_return:.4f}"
        )
    ex = res.exact
    if ex is not None and "chosen" in ex:
        opt = ex["optimum_travel_return"]
        line = (
            f"exact: chosen P_fail {ex['chosen']['p_fail_exact_uncapped']:.5f} "
            f"(no goal within the cap {ex['chosen']['p_no_goal_exact']:.5f}), "
            f"travel return {ex['chosen']['travel_return_exact']:.4f}"
        )
        if opt is not None:
            line += f"; optimum J*(Delta) = {opt:.4f}"
        if "mixture" in ex:
            line += f"; mixture travel return {ex['mixture']['travel_return_exact']:.4f}"
        lines.append(line)
    lines.extend(res.notes)
    return lines


def infeasible_line(res: TuneResult) -> str:
    s = res.settings
    best = res.best_upper
    where = ""
    if best is not None:
        where = f" (smallest certified P_fail bound {best.upper:.4f}, eta {best.eta:.6g}, seed {best.seed})"
    return (
        f"infeasible: no learned policy certified with P_fail <= {s.delta:g} at confidence {s.confidence:g} "
        f"within eta <= {s.eta_max:g}" + (f" and budget {s.budget:,}" if s.budget else "") + where
    )


def write_policy(run: Path, world: World, res: TuneResult, c: Candidate) -> None:
    """An ordinary run directory holding the one policy (eta, seed) of candidate ``c``."""
    run.mkdir(parents=True, exist_ok=False)
    e = eta_experiment(world.exp, c.eta, seeds=1)
    io.write_train(run, world_of(e), res.trials[c.trial].trained.single(c.row), 0.0)
    manifest = io.read_manifest(run)  # lists the run's one seed, index c.seed of the master seed
    manifest["tune_eta"] = {
        "note": f"seed index {c.seed} of master seed {e.train.seed}; `riskrl train` of this config with "
        f"train.seeds >= {c.seed + 1} retrains it",
        "delta": res.settings.delta,
    }
    (run / io.MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    io.record_all(run)  # a run directory of its own: estimate-risk and report may write into it


def write_tune(out: Path, world: World, res: TuneResult, record: Experiment | None = None) -> None:
    """config.yaml (``record``: the experiment as given, default the world's), tune.csv,
    certificate.json, tune.png and the chosen policy's run directory."""
    exp = world.exp
    frame = trace_frame(exp, res)
    tables = {TUNE_CSV: frame}
    io.write_tables(out, record or exp, tables)
    cert = certificate_dict(exp, res)
    (Path(out) / CERTIFICATE_JSON).write_text(json.dumps(cert, indent=2, default=_json_default) + "\n")
    write_tune_figure(Path(out) / TUNE_PNG, frame, res.reference, cert, res.reference_kind)
    if res.chosen is not None:
        write_policy(Path(out) / POLICY_DIR, world, res, res.candidates[res.chosen])
    if res.mixture is not None:
        m = res.mixture
        if m.safe != res.chosen:
            write_policy(Path(out) / MIX_SAFE_DIR, world, res, res.candidates[m.safe])
        write_policy(Path(out) / MIX_RISKY_DIR, world, res, res.candidates[m.risky])


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
