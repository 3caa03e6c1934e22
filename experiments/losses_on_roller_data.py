"""Does a viscous term or the body damping absorb the dissipation that biases f on MuJoCo roller data?

One 30 s multisine window of the project's MuJoCo roller model (``experiments/mujoco_validation.py``,
through ``experiments/mismatch_study.py``'s log maker, realistic sensor noise), fitted by least squares
(rigid model, default settings) with: the rolling law; coulomb-viscous; shared coulomb-viscous; the
body damping; and both. Prints each fit's errors against the MuJoCo model's own parameters and the
extra coefficients, for ``docs/identification_study.md``.

    python experiments/losses_on_roller_data.py [--duration 30] [--save LOG.npz | --load LOG.npz]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _fits():
    return (
        ("rolling", dict()),
        ("coulomb-viscous", dict(friction="coulomb-viscous")),
        ("coulomb-viscous, shared", dict(friction="coulomb-viscous", shared_friction=True)),
        ("rolling + body damping", dict(damping="body")),
        ("coulomb-viscous, shared + body damping", dict(friction="coulomb-viscous", shared_friction=True,
                                                        damping="body")),
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="length of the multisine log [s]")
    parser.add_argument("--save", default=None, help="write the noisy MuJoCo log here (.npz)")
    parser.add_argument("--load", default=None, help="fit this earlier log instead of simulating")
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, str(HERE))
    import mismatch_study as ms

    from identification import least_squares as ls
    from mecjax import recording as rec_io

    if args.load:
        rec = rec_io.load(args.load)
    else:
        t0 = time.perf_counter()
        rec = ms.mujoco_recordings(ms.Setting(mujoco_duration=args.duration), names=("multisine",))["multisine"]
        print(f"MuJoCo multisine, {args.duration:g} s, simulated in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        if args.save:
            rec_io.save(rec, args.save)
    truth = rec.meta["truth_identification"]
    print(f"truth: m_pc {truth['m_pc']:.4g} kg, I_pc {truth['I_pc']:.4g} kg m^2, I_k {truth['I_k']:.4g} kg m^2, "
          f"f {truth['f']:.4g} m")
    Nf = truth["m_pc"] * 9.81 / 4.0 * truth["f"]
    print("| fit | m_pc | I_pc | I_k | f | N f = m_pc g f / 4 | f covered | residual RMS [N m] | extra coefficients |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, kw in _fits():
        est = ls.fit_least_squares(rec, model="rigid", **kw)
        errs = []
        for name in ("m_pc", "I_pc", "I_k", "f"):
            errs.append(f"{100 * (est.parameters[name].value / truth[name] - 1):+.2f} %")
        pf = est.parameters["f"]
        errs.append(f"{100 * (est.parameters['m_pc'].value * 9.81 / 4.0 * pf.value / Nf - 1):+.2f} %")
        covered = "yes" if pf.ci95[0] <= truth["f"] <= pf.ci95[1] else "no"
        rms = (est.fit or {}).get("residual_rms", float("nan"))
        extra = ", ".join(f"{n} = {pe.value:.3g} +- {pe.stderr:.2g}" + (" (at bound)" if pe.bound_active else "")
                          for n, pe in est.parameters.items() if n.startswith(("tau_c", "b", "d_")))
        print(f"| {label} | " + " | ".join(errs) + f" | {covered} | {rms:.4g} | {extra or '-'} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
