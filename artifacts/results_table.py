"""Print the README's Results numbers from the committed summaries (``symreward analyze --json``).

Usage: python artifacts/results_table.py  (reads artifacts/{bc,c_thesis,a}/summary.json)
"""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parent


def _load(name: str) -> dict:
    return json.loads((ROOT / name / "summary.json").read_text())


def _convergence(report: dict) -> dict[tuple[str, str], dict]:
    return {(c["base"], c["new"]): c for c in report["training"]["convergence_comparisons"]}


def _time_tests(report: dict) -> dict[tuple[str, str], dict]:
    return {(c["a"], c["b"]): c for c in report["training"]["comparisons"] if c["measure"] == "time"}


def _summary(report: dict) -> dict[str, dict]:
    return {s["group"]: s for s in report["training"]["summary"]}


def _fmt_p(p: float | str | None) -> str:
    return "-" if p is None or isinstance(p, str) else f"{p:.2g}"


def arms_table(report: dict, family: str, base: str, arms: list[str]) -> None:
    summary, conv, time = _summary(report), _convergence(report), _time_tests(report)
    print(f"\n{family}: group | solved | KM median steps | speedup (median ratio) | speedup (ERT)"
          " | log-rank p (Holm) | MWU time-to-475 p (Holm), A12")
    for arm in [base, *arms]:
        s = summary[f"{family}/{arm}"]
        row = [f"{family}/{arm}", f"{s['successes']}/{s['n']}", str(s["km_median"])]
        c = conv.get((f"{family}/{base}", f"{family}/{arm}"))
        t = time.get((f"{family}/{base}", f"{family}/{arm}")) or time.get((f"{family}/{arm}", f"{family}/{base}"))
        if c is None:
            row += ["(baseline)", "", "", ""]
        else:
            row += [c["speedup_median"], c["speedup_ert"], _fmt_p(c.get("logrank_p_holm")),
                    f"{_fmt_p(t['p_holm'])}, {t['a12']:.2f}" if t else "-"]
        print(" | ".join(row))


def pair(report: dict, a: str, b: str) -> None:
    for c in report["training"]["comparisons"]:
        if {c["a"], c["b"]} == {a, b}:
            print(f"{c['measure']}: {c['a']} median {c['median_a']:.4g} vs {c['b']} {c['median_b']:.4g}:"
                  f" p={_fmt_p(c['p'])}, Holm p={_fmt_p(c['p_holm'])}, A12={c['a12']:.2f}")


def main() -> None:
    bc = _load("bc")
    for algo in ("ppo", "dqn"):
        arms_table(bc, f"B/{algo}", "none", ["manual", "random", "evolved"])
        pair(bc, f"B/{algo}/random", f"B/{algo}/evolved")
    for name in ("bc", "c_thesis"):
        rep = _load(name)
        print(f"\n== C ({name}) ==")
        variants = sorted({s["group"].split("/")[1] for s in rep["training"]["summary"]
                           if s["group"].startswith("C/")})
        for v in variants:
            arms_table(rep, f"C/{v}", "none", ["shaped"])
        # analyze's families are per variant (one comparison each); correct across the 8 here
        from statsmodels.stats.multitest import multipletests

        conv = _convergence(rep)
        raw = [conv[(f"C/{v}/none", f"C/{v}/shaped")]["logrank_p"] for v in variants]
        holm = multipletests(raw, method="holm")[1]
        print("log-rank p, Holm across the variants: "
              + ", ".join(f"{v} {_fmt_p(h)}" for v, h in zip(variants, holm)))
    a = _load("a")
    print("\n== A ==")
    for s in a["evolution"]["summary"]:
        print(f"{s['group']}: median {s['median']:.1f}, IQM {s['iqm']:.1f}, max {s['max']:.1f}")
    for c in a["evolution"]["comparisons"]:
        print(f"{c['a']} vs {c['b']}: p={_fmt_p(c['p'])}, Holm p={_fmt_p(c['p_holm'])}, A12={c['a12']:.2f}")


if __name__ == "__main__":
    main()
