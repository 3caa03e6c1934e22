"""Figure of the benchmark report: throughput against batch size."""

from __future__ import annotations

from pathlib import Path


def throughput(report: dict, path) -> Path:
    """Plot robot-steps/s against batch size for mecjax and each baseline (RK4, both models).

    Args:
        report: the dict :func:`mecjax.benchmarks.suite.run` returns (or its JSON).
        path: the PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    rows = report.get("forward", []) + [r for r in report.get("baselines", []) if r.get("available", True)]
    styles = {"mecjax": "o-", "numpy": "s--", "diffrax": "^:", "scipy": "x"}
    colors = {"mecjax": "C0", "numpy": "C2", "diffrax": "C3", "scipy": "C4"}
    for ax, model in zip(axes, ("paper", "rigid")):
        for impl in ("mecjax", "numpy", "diffrax", "scipy"):
            for dtype in ("float64", "float32"):
                sel = sorted((r for r in rows if r["impl"] == impl and r["model"] == model and r["dtype"] == dtype
                              and r["method"] in ("rk4", "DOP853 rtol=1e-08", "DOP853 rtol=1e-8")), key=lambda r: r["batch"])
                if not sel:
                    continue
                label = f"{impl} {'RK4' if impl != 'scipy' else 'DOP853'} {dtype}"
                ax.loglog([r["batch"] for r in sel], [r["robot_steps_per_s"] for r in sel], styles[impl],
                          color=colors[impl], label=label, alpha=1.0 if dtype == "float64" else 0.5,
                          markerfacecolor=None if dtype == "float64" else "none")
        for r in report.get("ceiling", []):
            if r["model"] == model and r["method"] == "rk4":
                ax.axhline(r["ceiling_robot_steps_per_s"], color="gray", lw=0.8,
                           ls="-" if r["dtype"] == "float64" else "--")
                ax.text(1, r["ceiling_robot_steps_per_s"] * 1.1, f"arithmetic ceiling {r['dtype']}", fontsize=7,
                        color="gray")
        ax.set_title(f"{model} model, 1 ms steps")
        ax.set_xlabel("batch size [robots]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("throughput [robot-steps/s]")
    for ax in axes:
        ax.legend(fontsize=7, loc="lower right")
    m = report.get("machine", {})
    fig.suptitle(f"{m.get('device', '')} {m.get('cpu_model', '')}, {m.get('cpu_count', '?')} cores", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
