"""Summary tables of a run directory: one row per eta (``summary.csv`` / ``summary.md``).

Columns of ``summary_table`` (NaN where the run lacks the phase or the method does not apply):

* ``eta``, ``seeds`` (seeds in the run), ``diverged`` (seeds whose training diverged; they are
  left out of the Q means and sds, not of the P_fail / return columns: their greedy policy is
  still the policy the run ended with), ``start_N`` .. ``start_E`` (seeds whose greedy action
  at I is that action) and ``start_actions`` (the same as text, e.g. ``W 9, E 1``).
* ``q_I_W_mean``, ``q_I_W_sd``, ``q_I_E_mean``, ``q_I_E_sd``: Q(I, W), Q(I, E) at the end of
  training (last logged block), mean and sd (ddof=1) over seeds; ``q_I_W_exact``,
  ``q_I_E_exact``: Q* by value iteration (grids).
* ``p_fail_td_mean``, ``p_fail_td_sd``, ``p_fail_td_median``: final TD(0) estimate V(I) over
  seeds (runs whose TD(0) diverged have a blank estimate and are skipped).
* ``p_fail_mc_mean``, ``p_fail_mc_sd``, ``p_fail_mc_median``: the Monte Carlo P_fail over seeds;
  ``p_fail_mc_pooled_low`` / ``_high``: 95% Wilson interval of all seeds' rollouts pooled (rollout
  noise only, not the spread between seeds); ``p_timeout_mc_mean``.
* ``p_fail_mc_start_N`` .. ``_E``: mean MC P_fail of the seeds with that greedy action at I, and
  ``p_fail_mc_by_start`` the same as text (``W 7: 0.607; S 2: 0.996; N 1: 1.000``). When seeds
  split between routes the mean +/- sd lies between them, where no policy is; these and the
  median show the split.
* ``p_fail_exact_mean``: mean over seeds of the exact P_fail (within the step cap) of each seed's
  learned policy; ``p_fail_exact_optimal``: exact P_fail of the optimal policy (grids).
* ``return_mc_mean``, ``steps_mc_mean``: travel return (-lambda * steps + R^G on reaching the
  goal) and episode length of the greedy policy, Monte Carlo means over seeds.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from riskrl.base.files import SUMMARY_CSV, SUMMARY_MD
from riskrl.base.stats import wilson_interval
from riskrl.report.data import RunData, final_values, start_actions

CONFIDENCE = 0.95


def _diverged_by_run(data: RunData) -> pd.DataFrame | None:
    """(group, seed, diverged) per run, from the policy file or train.csv."""
    key = data.key
    if data.runs is not None and data.diverged is not None:
        return pd.DataFrame({key: data.runs.group, "seed": data.runs.seed, "diverged": data.diverged})
    if data.train is not None and "diverged" in data.train:
        return data.train.groupby([key, "seed"], as_index=False)["diverged"].first()
    return None


def summary_table(data: RunData) -> pd.DataFrame:
    """One row per eta (or Delta); see the module docstring for the columns."""
    key = data.key
    div = _diverged_by_run(data)
    ok = None if div is None else div[~div["diverged"].astype(bool)][[key, "seed"]]
    exact = data.optimal
    starts = start_actions(data)
    names, followed = data.world.action_names, data.world.report_actions
    rows = []
    for e, eta in enumerate(data.groups):
        row: dict[str, object] = {key: eta, "seeds": data.n_seeds}
        row["diverged"] = (
            int(div.loc[div[key] == eta, "diverged"].astype(bool).sum()) if div is not None else 0
        )
        if starts is not None:
            mine = starts[data.rows(e)] if data.runs is not None else starts
            counts = {a: int((mine == a).sum()) for a in names}
            row.update({f"start_{a}": counts[a] for a in names})
            row["start_actions"] = ", ".join(
                f"{a} {n}" for a, n in sorted(counts.items(), key=lambda kv: -kv[1]) if n
            )
        if data.train is not None:
            for a in followed:
                col = f"q_start_{a}"
                vals = _keep(final_values(data.train, col, key), ok, key)
                vals = vals.loc[vals[key] == eta, col]
                row[f"q_I_{a}_mean"] = vals.mean()
                row[f"q_I_{a}_sd"] = vals.std(ddof=1)
                row[f"q_I_{a}_exact"] = exact[eta].q_start[a] if eta in exact else math.nan
        rs = data.risk_summary
        if rs is not None:
            # Every seed's greedy policy counts here, diverged or not: it is the policy the run
            # ended with (its Q values, above, are not meaningful).
            mine = rs[rs[key] == eta]
            row["p_fail_td_mean"] = mine["p_fail_td"].mean()
            row["p_fail_td_sd"] = mine["p_fail_td"].std(ddof=1)
            row["p_fail_td_median"] = mine["p_fail_td"].median()
            row["p_fail_mc_mean"] = mine["p_fail_mc"].mean()
            row["p_fail_mc_sd"] = mine["p_fail_mc"].std(ddof=1)
            row["p_fail_mc_median"] = mine["p_fail_mc"].median()
            if "start_action" in mine:
                # Seeds that split between routes: the mean lies between them, so say per route.
                by = mine.groupby("start_action")["p_fail_mc"]
                means, sizes = by.mean(), by.size()
                row.update({f"p_fail_mc_start_{a}": means.get(a, math.nan) for a in names})
                order = sorted(sizes.index, key=lambda a: (-sizes[a], names.index(a)))
                row["p_fail_mc_by_start"] = "; ".join(f"{a} {sizes[a]}: {means[a]:.3f}" for a in order)
            mc = mine.dropna(subset=["p_fail_mc", "mc_episodes"])
            if len(mc):
                n = mc["mc_episodes"].astype(float)
                fails = np.round(mc["p_fail_mc"] * n).sum()
                low, high = wilson_interval(fails, n.sum(), CONFIDENCE)
                row["p_fail_mc_pooled_low"], row["p_fail_mc_pooled_high"] = float(low), float(high)
            else:
                row["p_fail_mc_pooled_low"] = row["p_fail_mc_pooled_high"] = math.nan
            row["p_timeout_mc_mean"] = mine["p_timeout_mc"].mean()
            row["p_fail_exact_mean"] = mine["p_fail_exact"].mean() if "p_fail_exact" in mine else math.nan
            row["return_mc_mean"] = mine["travel_return_mc"].mean()
            row["steps_mc_mean"] = mine["steps_mc"].mean()
        row["p_fail_exact_optimal"] = exact[eta].p_fail if eta in exact else math.nan
        if data.multiplier_summary is not None:
            row.update(_multiplier_columns(data.frame(data.multiplier_summary, eta)))
        rows.append(row)
    return pd.DataFrame(rows)


def _multiplier_columns(mine: pd.DataFrame) -> dict[str, object]:
    """The online multiplier's columns of one Delta (multiplier_summary.csv rows; a file of an
    older riskrl without eta_last gives its eta_final)."""
    last = "eta_last" if "eta_last" in mine else "eta_final"
    row: dict[str, object] = {
        "eta_last_mean": mine[last].mean(),
        "eta_last_sd": mine[last].std(ddof=1),
        "eta_star": mine["eta_star"].iloc[0] if len(mine) else math.nan,
        "j_star": mine["j_star"].iloc[0] if len(mine) and "j_star" in mine else math.nan,
    }
    for which in ("last", "mixture"):
        for name in (f"p_fail_{which}", f"travel_return_{which}"):
            if name in mine:
                row[f"{name}_mean"] = mine[name].mean()
        if f"feasible_{which}" in mine:
            row[f"feasible_{which}"] = int(mine[f"feasible_{which}"].astype(bool).sum())
    return row


def _keep(df: pd.DataFrame, ok: pd.DataFrame | None, key: str = "eta") -> pd.DataFrame:
    """Rows of runs that did not diverge."""
    if ok is None:
        return df
    return df.merge(ok, on=[key, "seed"], how="inner")


# --------------------------------------------------------------------------------------------
# Markdown


def _num(x: object, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "--"
    return f"{x:.{digits}f}"


def _pm(mean: object, sd: object, digits: int = 4) -> str:
    if mean is None or not math.isfinite(float(mean)):
        return "--"
    if sd is None or not math.isfinite(float(sd)):
        return _num(mean, digits)
    return f"{float(mean):.{digits}f} ± {float(sd):.{digits}f}"


def summary_markdown(data: RunData, table: pd.DataFrame) -> str:
    """``summary.md``: the table for a reader, with what each number is."""
    exp = data.exp
    lines = [
        f"# {exp.name}: summary",
        "",
        f"Run directory `{data.path}`; {data.n_seeds} seeds x {exp.train.episodes:,} training episodes "
        f"({exp.train.algorithm}); risk: {exp.risk.episodes:,} TD(0) episodes and "
        f"{exp.risk.mc_episodes:,} Monte Carlo rollouts per policy, step cap {exp.risk.max_steps} "
        f"(timeout: {exp.risk.timeout}).",
        "",
    ]
    by_action = "p_fail_mc_by_start" in table
    header = [
        "eta" if data.key == "eta" else "Delta",
        "greedy action at I (seeds): mean P_fail MC" if by_action else "greedy action at I (seeds)",
        *(f"Q(I,{a}) end" for a in data.world.report_actions),
        "P_fail TD(0)",
        "P_fail MC mean [95% Wilson, pooled]",
        "P_fail MC median",
    ]
    if data.world.reference_kind.exact:
        header.append("P_fail exact (learned / optimal)")
    header += ["return (MC)", "steps (MC)", "diverged"]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for _, r in table.iterrows():

        def col(name: str, r=r) -> object:
            return r[name] if name in r.index else math.nan

        q = []
        for a in data.world.report_actions:
            text = _pm(col(f"q_I_{a}_mean"), col(f"q_I_{a}_sd"), 3)
            if math.isfinite(float(col(f"q_I_{a}_exact"))):
                text += f" (exact {col(f'q_I_{a}_exact'):.3f})"
            q.append(text)
        mc = _num(col("p_fail_mc_mean"))
        if math.isfinite(float(col("p_fail_mc_pooled_low"))):
            mc += f" [{col('p_fail_mc_pooled_low'):.4f}, {col('p_fail_mc_pooled_high'):.4f}]"
        starts = col("p_fail_mc_by_start") if by_action else col("start_actions")
        cells = [
            f"{r[data.key]:g}",
            starts if isinstance(starts, str) else "--",
            *q,
            _pm(col("p_fail_td_mean"), col("p_fail_td_sd")),
            mc,
            _num(col("p_fail_mc_median")),
        ]
        if data.world.reference_kind.exact:
            cells.append(f"{_num(col('p_fail_exact_mean'))} / {_num(col('p_fail_exact_optimal'))}")
        cells += [
            _num(col("return_mc_mean"), 3),
            _num(col("steps_mc_mean"), 2),
            f"{int(r['diverged'])} of {int(r['seeds'])}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    exact_note = (
        " Exact: 'learned' is the mean over seeds of each learned policy's exact P_fail within the "
        "step cap; 'optimal' is the optimal policy of the Lagrangian reward (value iteration), "
        "untruncated."
        if data.world.reference_kind.exact
        else ""
    )
    lines += [
        "",
        "Mean ± sd are over seeds (sample sd); seeds whose training diverged are left out of the Q "
        "columns only (their greedy policy is still evaluated). Q at the end is the last "
        "logged value of Q(I, a). P_fail TD(0) is the final V(I). MC: mean over seeds, and the "
        "Wilson interval of all seeds' rollouts pooled, which covers rollout noise only, not the "
        "spread between seeds. When seeds split between routes (the action column: the seeds with "
        "each greedy action at I and their mean MC P_fail) the mean lies between the routes, "
        f"where no learned policy is; the median is a typical seed.{exact_note} Return is the "
        "travel return -lambda * steps + R^G on reaching the goal.",
    ]
    if data.multiplier_summary is not None:
        lines += multiplier_markdown(data, table)
    if data.missing:
        lines += [
            "",
            "Missing from this run: " + "; ".join(f"{m.what} (`{m.command}`)" for m in data.missing),
        ]
    return "\n".join(lines) + "\n"


def multiplier_markdown(data: RunData, table: pd.DataFrame) -> list[str]:
    """The online multiplier's section of summary.md (constrained runs)."""
    con = data.exp.constraint
    k = int(data.multiplier_summary["snapshots"].iloc[0])
    lines = [
        "",
        f"## Online multiplier: {con.method}, an update every {con.update_every:,} episodes",
        "",
        "| Delta | eta at the end (mean ± sd) | eta* (LP dual) | P_fail last iterate | P_fail mixture "
        "| return last | return mixture | J* (LP) | feasible last / mixture |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in table.iterrows():

        def col(name: str, r=r) -> object:
            return r[name] if name in r.index else math.nan

        lines.append(
            "| "
            + " | ".join(
                [
                    f"{r['delta']:g}",
                    _pm(col("eta_last_mean"), col("eta_last_sd"), 2),
                    _num(col("eta_star"), 2),
                    _num(col("p_fail_last_mean")),
                    _num(col("p_fail_mixture_mean")),
                    _num(col("travel_return_last_mean"), 3),
                    _num(col("travel_return_mixture_mean"), 3),
                    _num(col("j_star"), 3),
                    f"{int(col('feasible_last'))} / {int(col('feasible_mixture'))} of {int(r['seeds'])}",
                ]
            )
            + " |"
        )
    how = (
        "exact (uncapped, by policy evaluation; a mixture's values are the mean of its members')"
        if data.world.reference_kind.exact
        else f"Monte Carlo, {con.eval_episodes:,} rollouts per policy capped at risk.max_steps"
    )
    lines += [
        "",
        f"Means over seeds. 'eta at the end' is the eta of the last update interval, which the last "
        "iterate was trained at. 'Last iterate' is the greedy policy at the end of training, 'mixture' "
        f"the uniform mixture of the greedy policies after the last {k} updates (one drawn at the "
        f"start of each episode); their P_fail and travel return are {how}. Feasible: P_fail <= "
        "Delta, counted over seeds. eta* and J* are the constrained optimum's multiplier and travel "
        "return (the occupancy-measure LP over randomised policies, as `riskrl solve --delta`; the "
        "regret of a policy is J* - its return; -- where the Delta is infeasible or the model is not "
        "known exactly).",
    ]
    return lines


def write_tables(data: RunData, out_dir) -> tuple[pd.DataFrame, list]:
    """Write summary.csv and summary.md into ``out_dir``; returns the table and the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = summary_table(data)
    csv, md = out_dir / SUMMARY_CSV, out_dir / SUMMARY_MD
    table.to_csv(csv, index=False)
    md.write_text(summary_markdown(data, table))
    return table, [csv, md]
