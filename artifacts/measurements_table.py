"""Print the README's "Measurements" numbers from the committed summaries (``analyze --json``).

Usage: python artifacts/measurements_table.py
(reads artifacts/bc_metrics/summary.json: B at --scale 0.1 and C, 10 seeds x 500k steps each;
 artifacts/v/summary.json: experiment V at its default size)
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent
METRICS = ("trailing-100", "trailing-10", "eval")


def _load(name: str) -> dict:
    return json.loads((ROOT / name / "summary.json").read_text())


def _k(steps: float | None, censored: bool) -> str:
    if steps is None:
        return "n/a"
    return f"{'>' if censored else ''}{steps / 1000:.1f}k"


def convergence_table(report: dict, family: str, arms: list[str]) -> None:
    """KM median steps to 475 per arm and metric, with each metric's floor and largest speedup."""
    rows = {(r["group"], r["metric"]): r for r in report["training"]["convergence"]}
    comps = {(c["base"], c["new"], c["metric"]): c
             for c in report["training"]["convergence_comparisons"]}
    print(f"\n{family}: KM median steps to 475 (solved/n); speedup over none [95% CI], Holm p")
    for metric in METRICS:
        base = rows[(f"{family}/none", metric)]
        limit = comps.get((f"{family}/none", f"{family}/{arms[0]}", metric), {})
        print(f"  {metric} (floor {base['floor']:,} steps, largest speedup it can show "
              f"{limit.get('max_speedup_median_text', 'n/a')}x)")
        for arm in ["none", *arms]:
            r = rows[(f"{family}/{arm}", metric)]
            cell = f"    {arm:14s} {_k(r['km_median'], r['km_median_censored']):>8s} " \
                   f"({r['successes']}/{r['n']})"
            c = comps.get((f"{family}/none", f"{family}/{arm}", metric))
            if c is not None:
                cell += f"  {c['speedup_median']}, Holm p = {c['logrank_p_holm']:.2g}"
            print(cell)


def reward_scale(report: dict) -> None:
    print("\nconstant controls: does the function beat no shaping, and its own constant?")
    for r in report["training"]["reward_scale"]:
        print(f"  {r['metric']:13s} {r['group']:22s} vs {r['control'].split('/')[-1]:14s}"
              f" beats none: {r['beats_baseline']!s:5s} beats its constant:"
              f" {r['beats_control']!s:5s} -> {r['verdict']}")


def transfer(report: dict) -> None:
    print("\nC: B's evolved PPO function vs none per env, speedup [95% CI], Holm p (8 envs)")
    for c in report["training"]["convergence_comparisons"]:
        if c["family"].startswith("C/") and c["base"].endswith("/none") \
                and c["new"].endswith("/shaped"):
            print(f"  {c['family']:15s} {c['metric']:13s} {c['speedup_median']:24s}"
                  f" Holm p = {c['logrank_p_holm']:.2g}")


def validity(report: dict) -> None:
    print("\nV: Spearman rho [95% bootstrap CI] of a score with the final result (40 trees x 5"
          " seeds x 500k)")
    table: dict[tuple[str, str, str], dict[str, str]] = defaultdict(dict)
    for r in report["validity"]["rows"]:
        text = "n/a" if r["rho"] is None else \
            f"{r['rho']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]"
        table[(r["algo"], r["setting"], r["score"])][r["measure"]] = text
    for (algo, setting, score), cells in table.items():
        print(f"  {algo} {setting:26s} {score:11s} " +
              "  ".join(f"{m}: {cells.get(m, 'n/a')}" for m in (*METRICS, "auc")))
    for b in report["validity"]["baselines"]:
        print(f"  reference {b['group']}: " + ", ".join(
            f"{m} {_k(b[m], b[f'{m}_censored'])}" for m in METRICS))


def main() -> None:
    bc = _load("bc_metrics")
    arms = ["manual", "random", "evolved", "random_const", "evolved_const"]
    for algo in ("ppo", "dqn"):
        convergence_table(bc, f"B/{algo}", arms)
    reward_scale(bc)
    transfer(bc)
    validity(_load("v"))


if __name__ == "__main__":
    main()
