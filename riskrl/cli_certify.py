"""The ``riskrl certify`` command (Typer only), registered by ``riskrl.cli`` (which is at the
600-line limit of a module): parse the options, call ``pipelines.certify``, map the verdict to
the exit code. Errors are handled by ``cli.handle_errors`` around it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from riskrl.cli_options import say as _say

EXIT_CERTIFIED = 0
EXIT_NOT_CERTIFIED = 3  # refuted, or undecided within --max-episodes
EXIT_NOT_REPRODUCED = 1


def certify(
    target: Annotated[
        str | None,
        typer.Argument(
            metavar="TARGET",
            help="An experiment YAML file or run directory (riskrl's kernels), or gym:ID / gym:MODULE:ID "
            "(a Gymnasium env; MODULE is imported first and may register ID).",
        ),
    ] = None,
    policy: Annotated[
        str | None,
        typer.Argument(
            metavar="POLICY",
            help="module:function (batched observations -> actions), or for a riskrl world a policy file "
            "as `riskrl evaluate` reads (policy.csv, solve's tables, .npy, lattice CSV), or a saved "
            "Stable-Baselines3 model sb3:[ALGO:][stochastic:]PATH.zip (extra riskrl[sb3]; the zip records "
            "no class: PPO, A2C, DQN, SAC are told from it, else name ALGO, e.g. sb3:TD3:m.zip; "
            "deterministic actions unless stochastic:, then sampled from a stream of --seed).",
        ),
    ] = None,
    delta: Annotated[float | None, typer.Option(help="The threshold: certify P(failure) <= DELTA.")] = None,
    alpha: Annotated[float, typer.Option(help="Level: each wrong verdict has probability <= ALPHA.")] = 0.05,
    max_episodes: Annotated[int, typer.Option(help="Budget: undecided if no verdict by then.")] = 100_000,
    batch: Annotated[int, typer.Option(help="Episodes between two looks at the counts.")] = 100,
    seed: Annotated[int, typer.Option(help="Master seed of the rollouts (riskrl streams, env resets).")] = 0,
    out: Annotated[
        Path | None, typer.Option(help="Output directory [default: results/<name>-certify].")
    ] = None,
    timeout: Annotated[
        str,
        typer.Option(help="A truncated episode: fail (a failure), exclude (not counted) or ok (a success)."),
    ] = "fail",
    env_kwargs: Annotated[
        str | None, typer.Option(metavar="JSON", help='gym: keyword arguments of gymnasium.make, {"k": v}.')
    ] = None,
    failure_key: Annotated[
        str,
        typer.Option(help="gym: a step fails when info[KEY] is True or > 0 (or the 6-tuple's cost)."),
    ] = "cost",
    max_steps: Annotated[
        int | None,
        typer.Option(help="gym: truncate at N steps [default: 10000, beside the env's own limit]."),
    ] = None,
    select: Annotated[
        list[str] | None,
        typer.Option(
            metavar="KEY=VALUE", help="riskrl: pick the policy of a file with several: eta=15, seed=2."
        ),
    ] = None,
    set_: Annotated[
        list[str] | None, typer.Option("--set", metavar="KEY=VALUE", help="riskrl: override a config key.")
    ] = None,
    method: Annotated[
        str,
        typer.Option(
            help="The estimator: mc (plain Monte Carlo counts) or is (importance sampling: riskrl tabular "
            "worlds, deterministic policy tables; docs/certify.md)."
        ),
    ] = "mc",
    is_eps: Annotated[
        float, typer.Option(help="--method is: share of episodes drawn from the nominal model (0, 1].")
    ] = 0.1,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing output directory.")] = False,
    check: Annotated[
        Path | None,
        typer.Option(
            metavar="CERTIFICATE",
            help="Re-run a certificate.json's inputs; exit 0 if it reproduces, 1 if not.",
        ),
    ] = None,
) -> None:
    """Certify, sequentially, that POLICY fails with probability <= DELTA on TARGET.

    Episodes run in batches; after each, anytime-valid confidence bounds (beta-binomial mixture
    confidence sequences) decide: certified (upper bound < DELTA), refuted (lower bound > DELTA)
    or, at --max-episodes, undecided; each wrong verdict has probability <= ALPHA. Writes
    certificate.json and episodes.csv (docs/certify.md). Exit codes: 0 certified, 3 refuted or
    undecided, 2 bad input; with --check, 0 reproduced, 1 not.
    """
    from riskrl.base.errors import BadInput
    from riskrl.pipelines import certify as pipeline

    if check is not None:
        if target is not None or policy is not None:
            raise BadInput("--check: give only the certificate (its inputs name the target and the policy)")
        res = pipeline.check(check, progress=_say)
        for line in res.lines:
            _say(line)
        raise typer.Exit(EXIT_CERTIFIED if res.reproduced else EXIT_NOT_REPRODUCED)
    if target is None or policy is None:
        raise BadInput("certify: give TARGET and POLICY (or --check CERTIFICATE)")
    if delta is None:
        raise BadInput("--delta: required (the threshold P(failure) is certified against)")
    settings = pipeline.CertifySettings(
        delta, alpha, max_episodes, batch, seed, timeout, failure_key, max_steps,
        pipeline.parse_env_kwargs(env_kwargs), pipeline.parse_select(select or []), list(set_ or []),
        method, is_eps,
    )  # fmt: skip
    _, cert = pipeline.certify(target, policy, settings, out, force, progress=_say)
    raise typer.Exit(EXIT_CERTIFIED if cert["verdict"] == "certified" else EXIT_NOT_CERTIFIED)
