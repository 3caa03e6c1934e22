"""Small plotting helpers shared by the reproduction, the demos and the reports.

Figures are built with :class:`matplotlib.figure.Figure` on the Agg canvas
directly, never through ``pyplot``: nothing here opens a window, registers a
global figure, or changes the matplotlib backend of the caller (a notebook
keeps its own). matplotlib is imported inside the functions, so importing
mecjax does not import it.

* :func:`platform_outline`, :func:`wheel_outlines`: the platform's rectangle
  and its four wheels in the world frame (numbers, no plotting).
* :func:`draw_platform`: draws one pose of the platform on an ``Axes``.
* :func:`time_panels`: a labelled multi-panel plot of time series.
* :func:`new_figure`, :func:`save`: an Agg figure, and writing it as PNG.
"""

from __future__ import annotations

import os
from typing import Mapping, Sequence

import numpy as np

from .params import RobotParams

# Wheel order and positions in the platform frame (ERRATA: 1 front-left,
# 2 front-right, 3 rear-left, 4 rear-right; x forward, y left).
_WHEEL_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])


def _rotate(beta, points):
    c, s = np.cos(beta), np.sin(beta)
    return points @ np.array([[c, s], [-s, c]])


def platform_outline(params: RobotParams, pose) -> np.ndarray:
    """Corners of the platform's rectangle through the wheel centres
    ``(+-s_x, +-s_y)``, in the world frame, closed (first corner repeated).

    Args:
        params: robot parameters (``s_x``, ``s_y`` [m]).
        pose: (3,) ``[x, y, beta]`` [m, m, rad].

    Returns:
        (5, 2) world coordinates [m].
    """
    x, y, beta = (float(v) for v in np.asarray(pose))
    s_x, s_y = float(params.s_x), float(params.s_y)
    body = np.array([[s_x, s_y], [s_x, -s_y], [-s_x, -s_y], [-s_x, s_y], [s_x, s_y]])
    return _rotate(beta, body) + np.array([x, y])


def wheel_outlines(params: RobotParams, pose, width=None) -> np.ndarray:
    """The four wheels as rectangles of length ``2 R`` (along the platform's
    x axis) and ``width`` (default ``2 r``: the paper gives no wheel width,
    this is for drawing only), centred on the wheel centres.

    Args:
        params: robot parameters (``R, r, s_x, s_y`` [m]).
        pose: (3,) ``[x, y, beta]`` [m, m, rad].
        width: wheel width [m] for the drawing.

    Returns:
        (4, 5, 2) closed outlines of wheels 1..4 in world coordinates [m].
    """
    x, y, beta = (float(v) for v in np.asarray(pose))
    R = float(params.R)
    w = 2.0 * float(params.r) if width is None else float(width)
    centres = _WHEEL_SIGNS * np.array([float(params.s_x), float(params.s_y)])
    box = np.array([[R, w / 2], [R, -w / 2], [-R, -w / 2], [-R, w / 2], [R, w / 2]])
    wheels = centres[:, None, :] + box[None]
    return _rotate(beta, wheels.reshape(-1, 2)).reshape(4, 5, 2) + np.array([x, y])


def draw_platform(ax, params: RobotParams, pose, color="tab:blue", alpha=0.8, label=None, heading=True):
    """Draw the platform (rectangle, wheels, and an arrow along its x axis) at ``pose``.

    Args:
        ax: a matplotlib ``Axes``.
        params: robot parameters.
        pose: (3,) ``[x, y, beta]`` [m, m, rad].
        color, alpha: line colour and opacity.
        label: legend label for the rectangle (``None``: no entry).
        heading: draw an arrow from S along the platform's x axis.
    """
    body = platform_outline(params, pose)
    ax.plot(body[:, 0], body[:, 1], color=color, alpha=alpha, lw=1.0, label=label)
    for wheel in wheel_outlines(params, pose):
        ax.fill(wheel[:, 0], wheel[:, 1], color=color, alpha=0.35 * alpha, lw=0)
    if heading:
        x, y, beta = (float(v) for v in np.asarray(pose))
        length = float(params.s_x)
        ax.annotate(
            "",
            xy=(x + length * np.cos(beta), y + length * np.sin(beta)),
            xytext=(x, y),
            arrowprops=dict(arrowstyle="->", color=color, alpha=alpha, lw=1.0),
        )


def new_figure(nrows=1, ncols=1, figsize=(7.0, 4.5), sharex=True):
    """A figure on the Agg canvas (no pyplot, no backend change) and its axes.

    Returns:
        ``(fig, axes)`` with ``axes`` a flat list of ``nrows * ncols`` Axes.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, list(axes.ravel())


def save(fig, path, dpi=110) -> str:
    """Write ``fig`` as PNG to ``path`` (its folder must exist). Returns the path."""
    path = os.fspath(path)
    fig.savefig(path, dpi=dpi, format="png")
    return path


# One line style per wheel, so that equal wheel pairs (the paper's 1/4 and
# 2/3) stay visible on top of each other.
WHEEL_STYLES = (
    dict(color="tab:blue", ls="-", lw=2.2),
    dict(color="tab:orange", ls="-", lw=2.2),
    dict(color="tab:green", ls="--", lw=1.4),
    dict(color="tab:red", ls="--", lw=1.4),
)


# A panel whose series spread less than this, relative to their size (at
# least 1), is constant up to rounding: it is drawn as a flat line on a
# readable scale instead of autoscaling rounding noise to fill the panel.
FLAT_SPREAD = 1e-9


def _flat_limits(ax, ys) -> None:
    """Fix the y limits of a panel whose series are constant up to rounding (see :data:`FLAT_SPREAD`)."""
    values = np.concatenate([y.ravel() for y in ys]) if ys else np.zeros(0)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return
    size = max(1.0, float(np.max(np.abs(values))))
    if float(np.ptp(values)) > FLAT_SPREAD * size:
        return
    centre = float(np.mean(values))
    half = max(0.1 * abs(centre), 1e-3)
    ax.set_ylim(centre - half, centre + half)
    ax.text(0.99, 0.95, f"constant (spread {float(np.ptp(values)):.1g}: rounding)", transform=ax.transAxes,
            ha="right", va="top", fontsize="small", color="0.4")


def time_panels(
    t,
    panels: Sequence[tuple[str, Mapping[str, object]]],
    title: str | None = None,
    path=None,
    xlabel: str = "t [s]",
    styles: Mapping[str, dict] | None = None,
    figsize=None,
):
    """A column of time plots sharing the time axis.

    Args:
        t: (n,) times [s].
        panels: one ``(ylabel, {legend label: (n,) series})`` per panel, top to
            bottom; the y label should carry the unit, e.g. ``"x_s [m]"``.
            A panel with a single series gets no legend.
        title: figure title.
        path: if given, the PNG is written there.
        xlabel: label of the shared time axis.
        styles: optional line style (``plot`` keyword arguments) per legend label.
        figsize: figure size [in]; default grows with the number of panels.

    Returns:
        The matplotlib ``Figure``.
    """
    t = np.asarray(t)
    if not panels:
        raise ValueError("panels must hold at least one (ylabel, series) pair")
    n = len(panels)
    fig, axes = new_figure(n, 1, figsize=figsize or (7.0, 1.2 + 1.9 * n))
    styles = styles or {}
    for ax, (ylabel, series) in zip(axes, panels):
        for label, y in series.items():
            y = np.asarray(y)
            if y.shape != t.shape:
                raise ValueError(f"series {label!r} has shape {y.shape}, expected {t.shape} like t")
            ax.plot(t, y, label=label, **styles.get(label, {}))
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        _flat_limits(ax, [np.asarray(y) for y in series.values()])
        if len(series) > 1:
            ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel(xlabel)
    if title:
        fig.suptitle(title)
    if path is not None:
        save(fig, path)
    return fig
