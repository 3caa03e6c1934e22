"""Reporting an :class:`~identification.result.Estimate`: the table, ``result.json`` and figures."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import identifiability
from .base_parameters import UNITS
from .result import REPORTED, Estimate


def jsonable(x):
    """``x`` with NumPy arrays/scalars as lists/floats and non-finite floats as ``None``.

    Args:
        x: a nest of dicts, lists/tuples, NumPy/JAX arrays and scalars,
            strings and ``None``.

    Returns:
        The same nest with dict keys as ``str``, tuples and arrays as lists,
        booleans as ``bool``, integers as ``int``, floats as ``float`` (``nan``
        and ``inf`` as ``None``), and any other object as ``str(x)``.
    """
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if x is None or isinstance(x, str):
        return x
    if hasattr(x, "tolist"):
        return jsonable(x.tolist())
    return str(x)


def truth_of(meta_truth: dict | None) -> dict | None:
    """The reported parameters of a simulated recording's ``meta["truth"]`` (RobotParams fields),
    with ``m_pc = m_p + 4 m_k`` and ``I_pc = I_pzp + 4 I_kzp`` added.

    Args:
        meta_truth: ``meta["truth"]``: field name -> value in SI units, or
            ``None``/empty for a real recording.

    Returns:
        dict name -> float of the numeric entries, plus ``m_pc`` [kg] and
        ``I_pc`` [kg m^2] when their parts are present (given values are
        kept); ``None`` when there is no truth.
    """
    if not meta_truth:
        return None
    t = {k: float(v) for k, v in meta_truth.items() if isinstance(v, (int, float))}
    if "m_p" in t and "m_k" in t:
        t.setdefault("m_pc", t["m_p"] + 4.0 * t["m_k"])
    if "I_pzp" in t and "I_kzp" in t:
        t.setdefault("I_pc", t["I_pzp"] + 4.0 * t["I_kzp"])
    return t


def _fmt(x, width=11) -> str:
    if x is None or not np.isfinite(x):
        return "-".rjust(width)
    return f"{x:{width}.4g}"


def table(estimate: Estimate, truth: dict | None = None, *, show_warnings: bool = True) -> str:
    """The parameter table: name, estimate, standard error, 95 % interval, identifiable (and truth).

    Args:
        estimate: the :class:`~identification.result.Estimate` of a fit.
        truth: reported parameter name -> true value in SI units (see
            :func:`truth_of`); when given, a true-value and a relative-error
            column (in percent) are added.
        show_warnings: end with the fit's warnings (the command line prints
            them on stderr instead).

    Returns:
        Multi-line text: one row per reported parameter with its unit, then
        the base parameters (expression, value, standard error,
        identifiable), the rank and column-scaled condition number, the
        low-speed samples least squares left out, notes on undetermined
        parameters and the fit's warnings.
    """
    head = f"{'parameter':10s} {'estimate':>11s} {'std.err.':>11s} {'95 % interval':>25s}  {'identifiable':12s}"
    if truth:
        head += f" {'true':>11s} {'rel. err.':>10s}"
    lines = [f"model {estimate.model}, method {estimate.method}", head, "-" * len(head)]
    for name in REPORTED:
        pe = estimate.parameters[name]
        ci = (f"[{_fmt(pe.ci95[0]).strip()}, {_fmt(pe.ci95[1]).strip()}]"
              if np.isfinite(pe.value) and np.isfinite(pe.ci95).any() else "-")
        flag = "fixed" if pe.fixed else ("yes" if pe.identifiable else "no")
        if getattr(pe, "bound_active", False):
            flag += " (at bound)"
        row = f"{name:10s} {_fmt(pe.value)} {_fmt(pe.stderr)} {ci:>25s}  {flag:12s}"
        if truth:
            tv = truth.get(name)
            rel = 100.0 * (pe.value - tv) / tv if (tv and np.isfinite(pe.value)) else None
            row += f" {_fmt(tv)} {'-' if rel is None else f'{rel:+.3g} %':>10s}"
        lines.append(row + f"  [{UNITS[name]}]")
    for name, pe in estimate.parameters.items():  # the friction family's coefficients, the body damping, the offset
        if name in REPORTED:
            continue
        ci = f"[{_fmt(pe.ci95[0]).strip()}, {_fmt(pe.ci95[1]).strip()}]" if np.isfinite(pe.value) else "-"
        flag = "fixed" if pe.fixed else ("yes" if pe.identifiable else "no")
        if pe.bound_active:
            flag += " (at bound)"
        from .actuation import UNITS as _INPUT_UNITS

        unit = {"d_x": "N s/m", "d_y": "N s/m", "d_beta": "N m s/rad", "m_pc_c_x": "kg m", "m_pc_c_y": "kg m",
                "c_x": "m", "c_y": "m", **_INPUT_UNITS}.get(
            name, "N m s/rad" if name.startswith("b") else "N m")
        lines.append(f"{name:10s} {_fmt(pe.value)} {_fmt(pe.stderr)} {ci:>25s}  {flag:12s}" + ("" if not truth else " " * 23)
                     + f"  [{unit}]")
    lines.append("")
    lines.append("base parameters:")
    ident = (estimate.extra or {}).get("base_identifiable")
    exprs = (estimate.extra or {}).get("base_expressions", estimate.base_names)
    se = estimate.base_stderr()
    for j, name in enumerate(estimate.base_names):
        flag = "yes" if (ident is None or ident[j]) else "no"
        lines.append(f"  {name:7s} = {exprs[j]:26s} {_fmt(estimate.base_values[j])} +- {_fmt(se[j]).strip():9s} identifiable: {flag}")
    cond = estimate.condition_number
    lines.append(
        f"rank {estimate.rank} of {len((estimate.extra or {}).get('free', estimate.base_names))}, "
        "condition number (column-scaled) "
        f"{'inf' if not np.isfinite(cond) else f'{cond:.3g}'}"
    )
    missing = [n for n in ("m_pc", "I_pc", "I_k", "f") if n in estimate.parameters
               and not np.isfinite(estimate.parameters[n].value)]
    if missing:  # the one-line reason for the dashes in the table (the notes below give each its own)
        n_free = len((estimate.extra or {}).get("free", estimate.base_names))
        lines.append(f"no value for {', '.join(missing)}: the data determine {estimate.rank} of {n_free} parameter "
                     f"combinations, and not {'this one' if len(missing) == 1 else 'these'} (the notes below say why)")
    slow = (estimate.fit or {}).get("low_speed")
    if slow and slow.get("threshold", 0.0) > 0.0:  # least squares (identification.low_speed)
        total = slow["rows_dropped"] + slow["rows_kept"]
        margin = f", +-{slow['margin_s']:g} s" if slow.get("margin_s") else ""
        lines.append(f"low-speed samples left out: {slow['rows_dropped']} of {total} "
                     f"({100.0 * slow['rows_dropped'] / max(total, 1):.0f} %: a wheel below {slow['threshold']:g} rad/s "
                     f"or reversing{margin})")
    for name, pe in estimate.parameters.items():
        if not pe.identifiable and pe.note:
            lines.append(f"  {name}: {pe.note}")
    if show_warnings:
        for w in estimate.warnings:
            lines.append(f"warning: {w}")
    return "\n".join(lines)


def result_dict(estimate: Estimate, *, validation: dict | None = None, recordings=None, prediction=None) -> dict:
    """The content of ``result.json`` (JSON-friendly).

    Args:
        estimate: the :class:`~identification.result.Estimate` of a fit.
        validation: the held-out validation reports, a list with one
            :func:`identification.validation.validate` report per held-out
            file (each with its ``file``), stored under ``"validation"`` when
            given.
        recordings: the recordings' paths, stored as strings.
        prediction: a prediction report, stored under ``fit["prediction"]``.

    Returns:
        dict (passed through :func:`jsonable`) with ``model``, ``method``,
        ``recordings``, ``parameters``, ``base_parameters`` (expression, value,
        stderr, ci95, identifiable), ``base_covariance``, ``identifiability``
        (:func:`identification.identifiability.from_estimate`), ``fit``,
        ``trace`` and ``warnings``, values in SI units; ``assumed_constants`` when a model
        constant was assumed (:func:`identification.assumed_constants.report`: per constant its
        prior, the standard errors with and without it and its ``variance_share`` per parameter).
    """
    base = {}
    ident = (estimate.extra or {}).get("base_identifiable")
    exprs = (estimate.extra or {}).get("base_expressions", estimate.base_names)
    ci = (estimate.extra or {}).get("base_ci95")
    se = estimate.base_stderr()
    for j, name in enumerate(estimate.base_names):
        base[name] = {
            "expression": exprs[j],
            "value": estimate.base_values[j],
            "stderr": se[j],
            "ci95": list(ci[j]) if ci is not None else [None, None],
            "identifiable": bool(ident[j]) if ident is not None else True,
        }
    fit = dict(estimate.fit or {})
    if prediction is not None:
        fit["prediction"] = prediction
    out = {
        "model": estimate.model,
        "method": estimate.method,
        "recordings": [str(r) for r in (recordings or [])],
        "parameters": {name: estimate.parameters[name].to_json() for name in estimate.parameters},
        "base_parameters": base,
        "base_covariance": estimate.base_cov,
        "identifiability": identifiability.from_estimate(estimate),
        "fit": fit,
        "trace": estimate.trace,
        "warnings": list(estimate.warnings),
    }
    if (estimate.extra or {}).get("assumed_constants"):  # identification.assumed_constants: e.g. the lateral gain
        out["assumed_constants"] = estimate.extra["assumed_constants"]
    if "delay" in (estimate.extra or {}):  # least squares: the input delay [s] (identification.least_squares)
        out["delay"] = estimate.extra["delay"]
    if validation is not None:
        out["validation"] = validation
    return jsonable(out)


def _strip_series(v: dict) -> dict:
    return {k: val for k, val in v.items() if k != "series"}


# Points drawn per line of a figure at most (every k-th sample, k = n // FIGURE_POINTS):
# the figures are for looking at, result.json holds the numbers.
FIGURE_POINTS = 2500


def figure_names(n_fit: int, n_validate: int = 0, *, trace: bool = True) -> list[str]:
    """Every file :func:`figures` may write for ``n_fit`` fitted and ``n_validate`` held-out recordings.

    Args:
        n_fit: number of fitted recordings (their figures are numbered from 1).
        n_validate: number of held-out recordings (numbered from 1).
        trace: include the optimisation trace's figure.

    Returns:
        The file names, in the order :func:`figures` writes them; a figure
        that does not apply (no recorded motion, no trace) is not written.
    """
    names = []
    for i in range(1, n_fit + 1):
        names += [f"torques_fit_{i}.png", f"motion_fit_{i}.png"]
    for k in range(1, n_validate + 1):
        names += [f"torques_validation_{k}.png", f"motion_validation_{k}.png"]
    names.append("residuals.png")
    if trace:
        names.append("trace.png")
    return names


def figures(estimate: Estimate, out_dir, series: list, *, validation_series=None, labels=None,
            validation_labels=None) -> list:
    """Write the figures named by :func:`figure_names`; returns the file names written.

    Args:
        estimate: the fit.
        out_dir: folder to write into.
        series: time series of the fitted recordings (``validate(..., return_series=True)["series"]``).
        validation_series: the same for the held-out recordings (a list; one
            ``dict`` is taken as a list of one).
        labels: names of the fitted recordings for titles and legends
            (default ``recording 1, 2, ...``).
        validation_labels: names of the held-out recordings.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    written = []

    def line(ax, t, y, **style):
        # at most about FIGURE_POINTS points per line: a 30 s log at 1 kHz draws in a fraction of the time
        step = max(1, len(t) // FIGURE_POINTS)
        ax.plot(np.asarray(t)[::step], np.asarray(y)[::step], **style)

    def torque_fig(s, title, fname):
        fig, axes = plt.subplots(4, 1, figsize=(9, 8), sharex=True)
        for j, ax in enumerate(axes):
            line(ax, s["t_torque"], s["tau_measured"][:, j], lw=1.0, label="measured (filtered)")
            line(ax, s["t_torque"], s["tau_predicted"][:, j], lw=1.0, ls="--", label="predicted")
            ax.set_ylabel(f"tau{j + 1} [N m]")
        axes[0].legend(loc="upper right", fontsize=8)
        axes[0].set_title(title)
        axes[-1].set_xlabel("t [s]")
        fig.tight_layout()
        fig.savefig(out_dir / fname, dpi=110)
        plt.close(fig)
        written.append(fname)

    def motion_fig(s, title, fname):
        groups = list(s["recorded"])
        labels = {"phi": ("phi", "rad"), "phi_dot": ("phi_dot", "rad/s"), "pose": ("pose", "m, m, rad")}
        fig, axes = plt.subplots(len(groups), 1, figsize=(9, 3 * len(groups)), sharex=True, squeeze=False)
        for ax, g in zip(axes[:, 0], groups):
            rec, sim = s["recorded"][g], s["simulated"][g][: len(s["recorded"][g])]
            t = s["t"][: len(rec)]
            names = ("x", "y", "beta") if g == "pose" else tuple(f"wheel {j + 1}" for j in range(4))
            for j in range(rec.shape[1]):
                line(ax, t, rec[:, j], lw=1.0, color=f"C{j}", label=names[j])
                line(ax, t, sim[:, j], lw=1.0, ls="--", color=f"C{j}")
            name, unit = labels[g]
            ax.set_ylabel(f"{name} [{unit}]")
            ax.legend(fontsize=7, loc="best")
        axes[0, 0].set_title(title + " (solid: recorded, dashed: simulated)")
        axes[-1, 0].set_xlabel("t [s]")
        fig.tight_layout()
        fig.savefig(out_dir / fname, dpi=110)
        plt.close(fig)
        written.append(fname)

    def residual_fig(items, fname):
        has_phi = any("phi" in s["recorded"] for _, s in items)
        has_pose = any("pose" in s["recorded"] for _, s in items)
        n = 1 + has_phi + has_pose
        fig, axes = plt.subplots(n, 1, figsize=(9, 2.6 * n + 0.6), sharex=True, squeeze=False)
        axes = axes[:, 0]
        for label, s in items:
            r = s["tau_measured"] - s["tau_predicted"]
            line(axes[0], s["t_torque"], np.sqrt(np.mean(r**2, axis=1)), lw=0.8, label=label)
            k = 1
            if has_phi:
                if "phi" in s["recorded"]:
                    rec = s["recorded"]["phi"]
                    e = s["simulated"]["phi"][: len(rec)] - rec
                    line(axes[k], s["t"][: len(rec)], np.sqrt(np.mean(e**2, axis=1)), lw=0.8, label=label)
                k += 1
            if has_pose and "pose" in s["recorded"]:
                rec = s["recorded"]["pose"]
                e = s["simulated"]["pose"][: len(rec), :2] - rec[:, :2]
                line(axes[k], s["t"][: len(rec)], np.hypot(e[:, 0], e[:, 1]), lw=0.8, label=label)
        axes[0].set_ylabel("torque residual\nRMS over wheels [N m]")
        k = 1
        if has_phi:
            axes[k].set_ylabel("wheel-angle error\nRMS over wheels [rad]")
            k += 1
        if has_pose:
            axes[k].set_ylabel("position error [m]")
        axes[0].set_title("residuals (simulation from each recording's first state)")
        axes[-1].set_xlabel("t [s]")
        for ax in axes:
            ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out_dir / fname, dpi=110)
        plt.close(fig)
        written.append(fname)

    if isinstance(validation_series, dict):
        validation_series = [validation_series]
    validation_series = list(validation_series or [])
    labels = list(labels or [f"recording {i + 1}" for i in range(len(series))])
    validation_labels = list(validation_labels or [f"held-out {k + 1}" for k in range(len(validation_series))])
    items = []
    for i, s in enumerate(series):
        torque_fig(s, f"fit, {labels[i]}: torques ({estimate.model}, {estimate.method})", f"torques_fit_{i + 1}.png")
        if s["recorded"]:
            motion_fig(s, f"fit, {labels[i]}: motion", f"motion_fit_{i + 1}.png")
        items.append((f"fit: {labels[i]}", s))
    for k, s in enumerate(validation_series):
        torque_fig(s, f"held out, {validation_labels[k]}: torques", f"torques_validation_{k + 1}.png")
        if s["recorded"]:
            motion_fig(s, f"held out, {validation_labels[k]}: motion", f"motion_validation_{k + 1}.png")
        items.append((f"held out: {validation_labels[k]}", s))
    if items:
        residual_fig(items, "residuals.png")
    trace = estimate.trace or []
    if trace:
        costs = []
        for k, item in enumerate(trace):
            if isinstance(item, dict):
                costs.append(item.get("cost", item.get("loss", math.nan)))
            elif isinstance(item, (list, tuple)):
                costs.append(item[-1])
            else:
                costs.append(item)
        costs = np.asarray(costs, dtype=np.float64)
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.semilogy(np.arange(len(costs)), np.where(costs > 0, costs, np.nan), marker="o", ms=3)
        ax.set_xlabel("iteration")
        ax.set_ylabel("cost (weighted squared residuals / 2)")
        ax.set_title(f"optimisation trace ({estimate.method})")
        fig.tight_layout()
        fig.savefig(out_dir / "trace.png", dpi=110)
        plt.close(fig)
        written.append("trace.png")
    return written
