"""Why least squares missed issue 13's acceptance: change one thing of the study's setting at a time.

For one seed of ``experiments/real_robot_study.py``'s variants it simulates the
fit log with one option changed (no delay, no stale rows, no jitter, no
noise, one noise source only, a higher rate, another motion group or filter
cut-off) and fits it as the study does (``fit_least_squares`` with the mass
fixed, ``--delay auto`` unless the log has none, ``--friction coulomb-viscous``),
once by ordinary least squares (``motion_noise="none"``) and once with the
errors-in-variables correction (the default), and prints a Markdown table of
the errors of ``I_k``, ``I_pc``, ``f``, the ``b_i`` and the delay.

Usage::

    python experiments/real_robot_diagnosis.py                   # both variants, seed 0 (~5 min)
    python experiments/real_robot_diagnosis.py --variants current-1kHz --seed 1
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

NO_NOISE = {"pose_noise": "0", "twist_noise": "0", "current_noise": None}
# (label, changed simulate options: name -> value, None to drop, fit options)
CASES = {
    "current-1kHz": [
        ("the acceptance setting", {}, {}),
        ("no delay (fitted as 0)", {"delay": "0"}, {"delay": 0.0}),
        ("no stale rows", {"stale": "0"}, {}),
        ("no sensor noise", NO_NOISE, {}),
        ("current noise only", {"pose_noise": "0", "twist_noise": "0"}, {}),
        ("twist noise only", {"pose_noise": "0", "current_noise": None}, {}),
        ("motion from the pose", {}, {"source": "pose"}),
        ("filter cut-off 2 Hz", {}, {"cutoff": 2.0}),
        ("filter cut-off 10 Hz", {}, {"cutoff": 10.0}),
    ],
    "voltage-40Hz": [
        ("the acceptance setting", {}, {}),
        ("no sensor noise", NO_NOISE, {}),
        ("no noise, no jitter", {**NO_NOISE, "jitter": None}, {}),
        ("no noise, no jitter, no stale rows", {**NO_NOISE, "jitter": None, "stale": "0"}, {}),
        ("no noise, jitter or stale rows, no delay (fitted as 0)",
         {**NO_NOISE, "jitter": None, "stale": "0", "delay": "0"}, {"delay": 0.0}),
        ("the same at 1 kHz", {**NO_NOISE, "jitter": None, "stale": "0", "delay": "0", "rate": "1000"},
         {"delay": 0.0}),
        ("no noise, 1 kHz (delay, stale rows)", {**NO_NOISE, "jitter": None, "rate": "1000"}, {}),
        ("1 kHz with the noise (no jitter)", {"jitter": None, "rate": "1000"}, {}),
        ("encoders recorded (538 counts/rev; motion from phi)",
         {"record": "phi,phi_dot,pose,twist", "encoder_counts": "538"}, {"source": "phi"}),
    ],
}


def simulate(variant: str, seed: int, changes: dict, work: Path):
    """The fit log of ``variant`` with ``changes`` to its ``mecjax simulate`` options: (recording, truth)."""
    import real_robot_study as study
    from mecjax.cli import main
    from mecjax.recording import load

    opts = dict(zip(study.VARIANTS[variant][::2], study.VARIANTS[variant][1::2]))
    opts.update(dict(study.FRICTION_OPTIONS))
    for name, value in changes.items():
        flag = "--" + name.replace("_", "-")
        if value is None:
            opts.pop(flag, None)
        else:
            opts[flag] = value
    out = work / f"{variant}-{seed}-{abs(hash(tuple(sorted(changes.items()))))}.npz"
    argv = ["simulate", "--out", out, "--preset", "competition", "--duration", "30", "--seed", 2 * seed,
            "--overwrite", *[x for kv in opts.items() for x in kv], "--quiet"]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        if main([str(a) for a in argv]):
            raise RuntimeError(err.getvalue())
    sidecar = json.loads(out.with_suffix(".json").read_text())
    return load(out), study.truth_values(sidecar)


def fit(rec, truth, motion_noise: str, *, delay="auto", source="auto", cutoff=5.0) -> str:
    """One fit's errors as a table cell."""
    from identification.differentiation import FilterSpec
    from identification.least_squares import fit_least_squares

    est = fit_least_squares(rec, fixed={"m_pc": truth["m_pc"]}, spec=FilterSpec("butterworth", cutoff),
                            source=source, delay=delay, friction="coulomb-viscous", motion_noise=motion_noise)
    p = est.parameters

    def rel(name):
        e = p.get(name)
        if e is None or not np.isfinite(e.value):
            return "n/a"
        return f"{100 * (e.value / truth[name] - 1):+.1f}" + ("" if e.identifiable else "*")

    b = "/".join(rel(f"b_{i}") for i in range(1, 5))
    d = (est.extra.get("delay") or {}).get("value", 0.0)
    return f"{rel('I_k')} | {rel('I_pc')} | {rel('f')} | {b} | {1000 * d:.1f}"


def main(argv=None) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variants", nargs="+", choices=tuple(CASES), default=list(CASES))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="real_robot_diagnosis-") as tmp:
        for variant in args.variants:
            print(f"\n{variant}, seed {args.seed}: errors [%] (* not identifiable), delay [ms] (truth 20)\n")
            print("| change | fit | I_k | I_pc | f | b_1/b_2/b_3/b_4 | delay |")
            print("|---|---|---|---|---|---|---|")
            for label, changes, fit_opts in CASES[variant]:
                rec, truth = simulate(variant, args.seed, changes, Path(tmp))
                for mn, name in (("none", "ordinary"), ("auto", "corrected")):
                    print(f"| {label} | {name} | {fit(rec, truth, mn, **fit_opts)} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
