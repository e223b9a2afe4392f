"""`riskrl certify`: a sequential, anytime-valid verdict on P(failure) <= delta for one policy.

Episodes are rolled out in batches; after every batch the running counts go to ``decide`` (the
one function that decides, ``base.confseq.sequential_verdict``: beta-binomial mixture
confidence sequences), which stops at the first decisive batch -- *certified* (upper bound <
delta), *refuted* (lower bound > delta) -- or, at ``max_episodes``, *undecided*. Each wrong
verdict has probability <= alpha whatever the true P_fail and however many batches are looked at.

Targets (``certify_targets``): a riskrl experiment file or run directory, its policy rolled out by
riskrl's Monte Carlo kernels (batch j is the Monte Carlo stream of seed index j under master
seed ``seed``: the counts ``riskrl evaluate --seed j`` gives with ``train.seed`` = seed and
``risk.mc_episodes`` = the batch size), or ``gym:ID`` / ``gym:MODULE:ID``, any Gymnasium env
(``riskrl.gym.episodes``: episode e reset with its own seed derived from ``seed``).

Timeouts (``timeout``, an episode truncated -- by the step cap or the env -- without failing):
``fail`` counts it as a failure (the certified event is "failed or timed out"); ``exclude``
leaves it out of the counts (P(fail | not truncated)); ``ok`` counts it as a success (P(fail
before the end): envs whose episodes end at a horizon, as Safety-Gymnasium's 1,000 steps).

Everything is computed before anything is written; certificate.json and episodes.csv appear
together in a new directory (``io.staged_dir``) or not at all. ``check`` re-runs a certificate's
recorded inputs and compares verdict and counts (nothing written).
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy

import riskrl
from riskrl import io
from riskrl.base.confseq import (
    OUTCOMES,
    UNDECIDED,
    Verdict,
    lower_bound,
    sequential_verdict,
    upper_bound,
    verdict_prior,
)
from riskrl.base.errors import BadInput
from riskrl.base.files import CERTIFICATE_JSON, EPISODES_CSV
from riskrl.pipelines import certify_is
from riskrl.pipelines.certify_targets import (
    TIMEOUT_RULES,
    Batches,
    CertifySettings,
    Outcome,
    Target,
    make_target,
)
from riskrl.pipelines.common import Progress, default_out, quiet

METHOD = "beta-binomial mixture CS"
REFERENCES = [
    "Robbins (1970), Statistical methods related to the law of the iterated logarithm, "
    "Ann. Math. Statist. 41(5)",
    "Howard, Ramdas, McAuliffe & Sekhon (2021), Time-uniform, nonparametric, nonasymptotic confidence "
    "sequences, Ann. Statist. 49(2)",
    "Ding, Gandy & Hahn (2020), A simple method for implementing Monte Carlo tests, Comput. Stat. 35",
]
PROGRESS_EVERY = 5.0  # seconds between progress lines


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """``--env-kwargs '{"p": 0.1}'``: a JSON object, else BadInput."""
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except ValueError as e:
        raise BadInput(f"--env-kwargs: not JSON ({e})") from None
    if not isinstance(value, dict):
        raise BadInput(
            f'--env-kwargs: a JSON object is needed ({{"key": value}}), got {type(value).__name__}'
        )
    return value


def parse_select(items: list[str]) -> dict[str, float]:
    """``--select eta=15 --select seed=2``: which policy of a file with several."""
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in ("eta", "seed", "delta"):
            raise BadInput(f"--select {item}: expected eta=VALUE, seed=VALUE or delta=VALUE")
        try:
            out[key] = float(value)
        except ValueError:
            raise BadInput(f"--select {item}: {value!r} is not a number") from None
    if "seed" in out and out["seed"] != int(out["seed"]):
        raise BadInput(f"--select seed={out['seed']:g}: must be an integer")
    return out


# --------------------------------------------------------------------------------------------
# The decision


def decide(failures, sizes, delta: float, alpha: float, prior=None, bounds: bool = True) -> Verdict:
    """The sequential verdict on P_fail <= delta from per-batch counts: the first batch after
    which it is certified or refuted (``confseq.sequential_verdict``, each at level alpha).

    failures: (..., K) failures per batch (leading axes: independent runs); sizes: (K,) the
    episodes each batch counted. Batches that counted none (every episode a timeout, excluded)
    are no check point and are skipped; ``Verdict.batches`` counts the given batches up to the
    deciding one. With no counted episode at all: undecided, bounds (0, 1). ``bounds=False``:
    lower, upper NaN (as ``sequential_verdict``'s).
    """
    failures = np.asarray(failures, dtype=np.int64)
    sizes = np.asarray(sizes, dtype=np.int64)
    keep = np.flatnonzero(sizes > 0)
    prior = verdict_prior(delta) if prior is None else prior
    if keep.size == 0:
        shape = failures.shape[:-1]
        zero = np.zeros(shape, dtype=np.int64)
        return Verdict(
            np.full(shape, UNDECIDED, np.int8), zero, zero + sizes.size, np.zeros(shape), np.ones(shape)
        )
    v = sequential_verdict(failures[..., keep], delta, alpha, sizes[keep], prior, bounds)
    batches = keep[v.batches - 1] + 1
    if keep[-1] < sizes.size - 1:  # trailing empty batches were looked at too, when undecided
        batches = np.where(v.outcome == UNDECIDED, sizes.size, batches)
    return v._replace(batches=np.asarray(batches, dtype=np.int64))


def counted(got: Batches, timeout: str) -> tuple[np.ndarray, np.ndarray]:
    """(episodes counted, failures) per batch under the timeout rule (module docstring)."""
    return TIMEOUT_RULES[timeout](got)


def sequential(target: Target, s: CertifySettings, progress: Progress = quiet) -> Outcome:
    """Batches until the first decisive one (or the budget); see the module docstring.

    A target that computes batches cheaply together (``target.ahead`` > 1) gets rounds of 1, 2,
    4, ... batches; batches after the deciding one are discarded unseen by the verdict, so the
    result is the same as batch-by-batch (batch j's episodes depend on the seed and j alone).
    """
    n_batches = -(-s.max_episodes // s.batch)
    sizes = np.full(n_batches, s.batch, dtype=np.int64)
    sizes[-1] = s.max_episodes - s.batch * (n_batches - 1)
    n_prev = k_prev = 0
    runs: list[Batches] = []
    done, ahead = 0, 1
    t0 = last_line = time.perf_counter()
    while True:
        k = min(ahead, target.ahead, n_batches - done)
        got = target.batches(done, sizes[done : done + k], s.batch)
        n_new, f_new = counted(got, s.timeout)
        # The counts so far as one leading batch: it was no check point of a decision before
        # (or the loop would have stopped), so only the new batches can decide.
        v = decide(np.r_[k_prev, f_new], np.r_[n_prev, n_new], s.delta, s.alpha, bounds=False)
        outcome = int(v.outcome)
        if outcome != UNDECIDED and int(v.batches) < 2:
            raise RuntimeError("certify: the counts of earlier rounds decided; they should have stopped")
        use = int(v.batches) - 1 if outcome != UNDECIDED else k
        runs.append(got.take(use))
        done += use
        n_prev, k_prev = n_prev + int(n_new[:use].sum()), k_prev + int(f_new[:use].sum())
        now = time.perf_counter()
        if outcome != UNDECIDED or done >= n_batches:
            break
        if now - last_line >= PROGRESS_EVERY:
            low, high = bounds_at(n_prev, k_prev, s)
            progress(
                f"certify: {n_prev:,} episodes, {k_prev:,} failures, P_fail in [{low:.5g}, {high:.5g}] "
                f"so far (delta {s.delta:g})"
            )
            last_line = now
        ahead *= 2  # capped by target.ahead
    lower, upper = bounds_at(n_prev, k_prev, s)
    return Outcome(
        verdict=OUTCOMES[outcome],
        lower=lower,
        upper=upper,
        episodes=n_prev,
        failures=k_prev,
        timeouts=int(sum(int(b.timeout.sum()) for b in runs)),
        episodes_run=int(sum(int(b.run.sum()) for b in runs)),
        batches=done,
        seconds=time.perf_counter() - t0,
        rows={name: np.concatenate([b.rows[name] for b in runs]) for name in runs[0].rows},
    )


def bounds_at(episodes: int, failures: int, s: CertifySettings) -> tuple[float, float]:
    """The one-sided anytime-valid bounds at alpha each, with the verdict's prior (the
    ``lower`` / ``upper`` that ``sequential_verdict`` reports at a stopping point)."""
    if episodes == 0:
        return 0.0, 1.0
    prior = verdict_prior(s.delta)
    return (
        float(lower_bound(episodes, failures, s.alpha, prior)),
        float(upper_bound(episodes, failures, s.alpha, prior)),
    )


def _mc_fields(s: CertifySettings, res: Outcome) -> dict[str, Any]:
    return {
        "name": METHOD,
        "prior": verdict_prior(s.delta).tolist(),
        "prior_text": "equal-weight mixture of Beta(delta c, (1 - delta) c), c = 5, 50, 500, "
        "truncated below / above delta for the two one-sided tests",
        "references": REFERENCES,
    }


@dataclass(frozen=True)
class Method:
    """An estimator behind the verdict: ``run`` the sequential procedure, ``fields`` the
    certificate's ``method`` block, ``inputs`` the settings it reads beyond the common ones
    (recorded in certificate.json's inputs; plain Monte Carlo's record none, as before)."""

    run: Callable[[Target, CertifySettings, Progress], Outcome]
    fields: Callable[[CertifySettings, Outcome], dict[str, Any]]
    inputs: tuple[str, ...]
    check: Callable[[CertifySettings], None] = lambda s: None


METHODS: dict[str, Method] = {
    "mc": Method(sequential, _mc_fields, ()),
    "is": Method(certify_is.sequential_is, certify_is.method_fields, ("method", "is_eps"), certify_is.check),
}
METHOD_SETTINGS = ("method", "is_eps")  # CertifySettings fields that only some methods read


def method_of(s: CertifySettings) -> Method:
    if s.method not in METHODS:
        raise BadInput(f"--method {s.method}: choose one of {', '.join(METHODS)}")
    if s.method != "is" and s.is_eps != CertifySettings.is_eps:
        raise BadInput("--is-eps: applies to --method is")
    METHODS[s.method].check(s)
    return METHODS[s.method]


def recorded_inputs(s: CertifySettings, method: Method) -> dict[str, Any]:
    """certificate.json's ``inputs`` settings: the common ones and the method's own."""
    return {k: v for k, v in asdict(s).items() if k not in METHOD_SETTINGS or k in method.inputs}


# --------------------------------------------------------------------------------------------
# The command


def certify(
    target: str | Path,
    policy: str | Path,
    settings: CertifySettings,
    out: Path | None = None,
    force: bool = False,
    progress: Progress = quiet,
) -> tuple[Path, dict[str, Any]]:
    """Certify ``policy`` on ``target`` (module docstring); returns the output directory and
    certificate.json's content. Every input is checked before the first episode."""
    settings.check()
    method = method_of(settings)
    tgt = make_target(target, policy, settings)
    out = Path(out or default_out(f"{tgt.name}-certify"))
    io.check_out_path(out)
    if out.exists() and not force:
        raise BadInput(f"{out}: already exists; pass --force to replace it or --out DIR")
    progress(
        f"certify: {tgt.summary()}; P_fail <= {settings.delta:g} at alpha {settings.alpha:g}, batches of "
        f"{settings.batch:,} up to {settings.max_episodes:,} episodes, seed {settings.seed}"
    )
    try:
        res = method.run(tgt, settings, progress)
    finally:
        tgt.close()
    cert = certificate(settings, tgt, res)
    with io.staged_dir(out, force, "certify") as tmp:
        (tmp / CERTIFICATE_JSON).write_text(json.dumps(cert, indent=2) + "\n")
        io.write_columns(tmp / EPISODES_CSV, res.rows)
    for line in verdict_lines(cert):
        progress(line)
    progress(f"wrote {out / CERTIFICATE_JSON} and {EPISODES_CSV}")
    return out, cert


def verdict_lines(cert: dict[str, Any]) -> list[str]:
    c, iv = cert, cert["interval"]
    claim = f"P_fail <= {c['delta']:g}"
    timeouts = f", {c['timeouts']:,} timeouts ({c['timeout']})" if c["timeouts"] else ""
    return [
        f"{c['verdict']}: {claim} after {c['episodes']:,} episodes ({c['failures']:,} failures{timeouts}); "
        f"anytime-valid bounds [{iv['lower']:.5g}, {iv['upper']:.5g}] at alpha {c['alpha']:g} each",
        f"{c['episodes_run']:,} episodes in {c['seconds']:.2f} s "
        f"({c['episodes_per_second']:,.0f} episodes/s)",
    ] + (
        [f"importance-sampling estimate {c['method']['estimate']:.5g} (beta {c['method']['beta']:.4g})"]
        if "estimate" in c["method"]
        else []
    )


def certificate(s: CertifySettings, tgt: Target, res: Outcome) -> dict[str, Any]:
    """certificate.json: the verdict and counts, the method, and every input that reproduces it."""
    method = method_of(s)
    versions = {
        "riskrl": riskrl.__version__, "python": platform.python_version(), "numpy": np.__version__,
        "scipy": scipy.__version__, **tgt.versions(),
    }  # fmt: skip
    return {
        "verdict": res.verdict,
        "claim": f"P(failure) <= {s.delta:g}",
        "delta": s.delta,
        "alpha": s.alpha,
        "interval": {
            "lower": res.lower,
            "upper": res.upper,
            "meaning": "one-sided anytime-valid bounds at alpha each (together a two-sided confidence "
            "sequence at 2 alpha), at the stopping point",
        },
        "episodes": res.episodes,
        "failures": res.failures,
        "timeouts": res.timeouts,
        "episodes_run": res.episodes_run,
        "batches": res.batches,
        "timeout": s.timeout,
        "method": method.fields(s, res),
        "target": tgt.describe(),
        "policy": tgt.describe_policy(),
        "seed": s.seed,
        "batch": s.batch,
        "max_episodes": s.max_episodes,
        "versions": versions,
        "seconds": round(res.seconds, 4),
        "episodes_per_second": round(res.episodes_run / max(res.seconds, 1e-9), 1),
        "inputs": {
            "target": tgt.recorded_target,
            "policy": tgt.recorded_policy,
            **recorded_inputs(s, method),
        },  # fmt: skip
    }


# --------------------------------------------------------------------------------------------
# --check


@dataclass
class CheckResult:
    reproduced: bool
    lines: list[str]


def check(path: Path, progress: Progress = quiet) -> CheckResult:
    """Re-run certificate ``path``'s recorded inputs (nothing written): reproduced if the verdict
    and the counts are the same and the recorded files still have their SHA-256."""
    path = Path(path)
    cert = read_certificate(path)
    inputs = dict(cert["inputs"])
    target, policy = inputs.pop("target"), inputs.pop("policy")
    try:
        settings = CertifySettings(**inputs)
    except TypeError as e:
        raise BadInput(f"{path}: inputs: {e}") from None
    settings.check()
    method = method_of(settings)
    tgt = make_target(target, policy, settings)
    lines = []
    changed = [
        f"{what}'s {key} ({recorded.get('path') or recorded.get('entry_point') or recorded.get('source')}) "
        f"changed since: SHA-256 {recorded[key][:12]}... recorded, {(now.get(key) or 'none')[:12]}... now"
        for what, recorded, now in (
            ("target", cert["target"], tgt.describe()),
            ("policy", cert["policy"], tgt.describe_policy()),
        )
        for key in recorded
        if key.endswith("sha256") and recorded[key] and recorded[key] != now.get(key)
    ]
    progress(f"check: re-running {tgt.summary()} from {path}")
    try:
        res = method.run(tgt, settings, progress)
    finally:
        tgt.close()
    now = res.counts()
    was = {k: cert[k] for k in now}
    same = now == was
    text = ", ".join(f"{k} {now[k]:,}" if isinstance(now[k], int) else f"{k} {now[k]}" for k in now)
    if same:
        lines.append(f"check: reproduces {path}: {text}")
    else:
        diff = "; ".join(f"{k} {was[k]} recorded, {now[k]} now" for k in now if now[k] != was[k])
        lines.append(f"check: does NOT reproduce {path}: {diff}")
    lines += [f"check: {c}" for c in changed]
    return CheckResult(same and not changed, lines)


def read_certificate(path: Path) -> dict[str, Any]:
    """certificate.json, checked for the keys ``check`` reads; BadInput naming file and key."""
    try:
        cert = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise BadInput(f"{path}: no such file") from None
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise BadInput(f"{path}: not a readable certificate.json ({type(e).__name__})") from None
    if not isinstance(cert, dict):
        raise BadInput(f"{path}: not a certificate (a JSON object is expected)")
    needed = {
        "verdict": str, "episodes": int, "failures": int, "timeouts": int, "episodes_run": int,
        "batches": int, "inputs": dict, "target": dict, "policy": dict,
    }  # fmt: skip
    for key, kind in needed.items():
        if key not in cert:
            raise BadInput(f"{path}: no key {key!r}; not a certificate written by riskrl certify")
        if not isinstance(cert[key], kind) or (kind is int and isinstance(cert[key], bool)):
            raise BadInput(f"{path}: {key}: expected {kind.__name__}, got {type(cert[key]).__name__}")
    for key in ("target", "policy"):
        if not isinstance(cert["inputs"].get(key), str):
            raise BadInput(f"{path}: inputs.{key}: missing or not a string")
    return cert
