"""Two checks of output error's delay on issue 13's study logs (``experiments/real_robot_study.py``).

* ``input-noise``: the 1 kHz current logs with and without their current noise (the same seeds, so the
  same motion noise), ``--method both --delay auto``: output error's and least squares' delay;
* ``fix-ik``: the 40 Hz duty logs fitted with the wheel inertia ``I_k`` fixed at its truth besides the
  weighed mass: whether the delay's misses come from ``I_k`` held at its start.

Usage::

    python experiments/oe_delay_diagnosis.py input-noise --seeds 0,1,2,3 --duration 10 --json out.json
    python experiments/oe_delay_diagnosis.py fix-ik --seeds 2,8,11,12,16

Prints one line per fit (delay error and standard error [ms], covered, the parameters reported
identifiable) and writes every row to ``--json`` when given.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import real_robot_study as study  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("check", choices=("input-noise", "fix-ik"))
    parser.add_argument("--seeds", default="0,1,2,3")
    parser.add_argument("--duration", type=float, default=30.0, help="fit log length [s]")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    caps = study.capabilities()
    caps["k-step prediction (identify --horizons)"] = False  # the delay only: no held-out validation
    if args.check == "input-noise":
        base = study.VARIANTS["current-1kHz"]
        i = base.index("--current-noise")
        study.VARIANTS["current-1kHz-exact-current"] = base[:i] + base[i + 2:]
        variants = ["current-1kHz", "current-1kHz-exact-current"]
    else:
        original = study.identify_args

        def with_ik(fit, held, out, mass, method, caps):
            a = original(fit, held, out, mass, method, caps)
            truth = study.truth_values(json.loads(Path(fit).with_suffix(".json").read_text()))
            i = a.index("--fix")
            a[i + 2:i + 2] = ["--fix", f"I_k={truth['I_k']!r}"]
            return a

        study.identify_args = with_ik
        variants = ["voltage-40Hz"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for variant in variants:
            for seed in (int(s) for s in args.seeds.split(",")):
                t0 = time.perf_counter()
                row = study.run_seed(variant, seed, Path(tmp), duration=args.duration, held_duration=2.0,
                                     method="both", caps=caps)
                row["variant"] = variant
                rows.append(row)
                if row["status"] != "ok":
                    print(variant, seed, row["status"], row.get("reason"), flush=True)
                    continue
                o, ls = row["delay"], row["ls"]["delay"]
                names = sorted(k for k in row["parameters"] if not k.startswith("_"))
                print(f"{variant} seed {seed} ({time.perf_counter() - t0:.0f} s): output error "
                      f"{1e3 * o['error']:+.2f} ms (se {1e3 * o['stderr']:.2f}, covered {o['covered']}), least squares "
                      f"{1e3 * ls['error']:+.2f} ms; identifiable: {', '.join(names)}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
