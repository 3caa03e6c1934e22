"""Compare two runs of ``experiments/real_robot_study.py --method both``: output error with least squares' delay
held fixed (before) against output error estimating the delay (after, ``--delay auto`` refined by output error).

Usage::

    python experiments/real_robot_study.py --seeds 5 --method both --json before.json --doc before.md   # old code
    python experiments/real_robot_study.py --seeds 5 --method both --json after.json --doc after.md     # new code
    python experiments/oe_delay_compare.py before.json after.json

Prints, per variant, a markdown table: the delay's error [ms] (mean |error|, worst, share within 2 ms, 95 %
coverage), per parameter (identifiable in n seeds, within 3 %, coverage, worst |error|), and output error's fit
time [s] (its stage of ``mecjax identify``, compilation included).
"""

from __future__ import annotations

import json
import sys

import numpy as np


def _delay(rows):
    d = [r["delay"] for r in rows if r.get("status") == "ok" and r.get("delay")]
    err = np.array([abs(x["error"]) for x in d]) * 1e3
    cov = [x["covered"] for x in d if x["covered"] is not None]
    if not d:
        return "-"
    return (f"{err.mean():.2f} / {err.max():.2f} ms, {np.mean(err <= 2.0):.0%} within 2 ms, "
            f"{np.mean(cov):.0%} covered" if cov else f"{err.mean():.2f} / {err.max():.2f} ms")


def _param(rows, name):
    s = [r["parameters"][name] for r in rows if r.get("status") == "ok" and name in r.get("parameters", {})]
    if not s:
        return "not identifiable"
    err = np.array([abs(x["rel_error"]) for x in s])
    cov = [x["covered"] for x in s if x["covered"] is not None]
    return (f"{len(s)}: {np.mean(err <= 0.03):.0%} / {np.mean(cov):.0%} ({100 * err.max():.1f} %)")


def _time(rows):
    t = [r["fit_s"] for r in rows if r.get("status") == "ok" and r.get("fit_s")]
    return f"{np.mean(t):.1f} / {np.max(t):.1f}" if t else "-"


def _prediction(rows):
    q = [r["prediction_fitted_m"] / r["prediction_true_m"] for r in rows
         if r.get("status") == "ok" and r.get("prediction_fitted_m") and r.get("prediction_true_m")]
    return f"{np.mean(q):.3f} / {np.max(q):.3f}" if q else "-"


def table(before: dict, after: dict) -> str:
    out = []
    for variant in after["rows"]:
        b, a = before["rows"].get(variant, []), after["rows"][variant]
        names = sorted({n for r in b + a for n in r.get("parameters", {}) if not n.startswith("_")})
        out += [f"#### {variant} ({len(a)} seeds)", "",
                "| | output error, least squares' delay held | output error estimates the delay |", "|---|---|---|",
                f"| delay: mean / worst error, within 2 ms, covered | {_delay(b)} | {_delay(a)} |",
                f"| least squares' delay (the start) | {_delay([r['ls'] for r in b if 'ls' in r])} | "
                f"{_delay([r['ls'] for r in a if 'ls' in r])} |"]
        for name in names:
            out.append(f"| `{name}`: seeds identifiable: within 3 % / covered (worst) | {_param(b, name)} | "
                       f"{_param(a, name)} |")
        out += [f"| 1 s prediction, fitted / true parameters' position RMS, mean / worst | {_prediction(b)} | "
                f"{_prediction(a)} |",
                f"| output error's fit time, mean / max [s] | {_time(b)} | {_time(a)} |", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    before, after = (json.loads(open(p).read()) for p in argv)
    print(table(before, after))
    return 0


if __name__ == "__main__":
    sys.exit(main())
