"""One time base for fields sampled at different times.

The scheme (:func:`align`):

* ``base = "input"`` (default): the sample times are the input's own
  stamps (``tau``, ``current`` or ``duty``), so the logged inputs are kept
  exactly as logged;
* ``base = "rate"``: a uniform grid at the given rate, starting at the
  first time every field has a sample.

On those times every *motion* field is interpolated linearly between its
two neighbouring samples (angles unwrapped first, so a heading that wraps
at pi is interpolated the short way), and every *input* field that is not
the time base (``voltage``; all inputs on a ``rate`` grid) is held: the
latest sample at or before the time (zero-order hold, as a motor driver
applies it). Nothing is extrapolated: times before a field's first sample
or after its last are dropped (counted in the result), never filled in.
"""

from __future__ import annotations

import numpy as np

__all__ = ["align", "sort_stamps", "INPUT_FIELDS"]

INPUT_FIELDS = ("tau", "current", "duty", "voltage")


def sort_stamps(stamps, values, where: str):
    """``(stamps, values)`` in time order; ``ValueError`` (naming ``where``) on a repeated stamp.

    Args:
        stamps: (M,) sample times (any unit, int or float).
        values: (M, k) samples.
        where: the source of the samples, for messages (a topic).

    Returns:
        The sorted ``(stamps, values)``.
    """
    stamps = np.asarray(stamps)
    if stamps.size < 2:
        raise ValueError(f"{where}: {stamps.size} sample(s); at least 2 are needed")
    order = np.argsort(stamps, kind="stable")
    s = stamps[order]
    dup = np.flatnonzero(np.diff(s) == 0)
    if dup.size:
        a, b = sorted((int(order[dup[0]]), int(order[dup[0] + 1])))
        raise ValueError(f"{where}: messages {a + 1} and {b + 1} have the same time stamp {s[dup[0]]}")
    return s, np.asarray(values)[order]


def _hold(ts, vs, t):
    k = np.searchsorted(ts, t, side="right") - 1
    return vs[k]


def _linear(ts, vs, t):
    return np.column_stack([np.interp(t, ts, vs[:, j]) for j in range(vs.shape[1])])


def align(series: dict, input_name: str, base: str = "input", rate: float | None = None, scale: float = 1.0):
    """Put every field on one time base (the module docstring gives the scheme).

    Args:
        series: field name -> ``(stamps (M,), values (M, k))``, each sorted
            (:func:`sort_stamps`), stamps in one unit for all fields.
        input_name: the field whose stamps are the time base with
            ``base="input"`` (``"tau"``, ``"current"`` or ``"duty"``).
        base: ``"input"`` or ``"rate"``.
        rate: the grid's rate [Hz] with ``base="rate"``.
        scale: seconds per stamp unit (1e-9 for nanoseconds).

    Returns:
        ``(t0, t, values, dropped)``: ``t0`` the first time (in stamp
        units), ``t`` (N,) [s] from ``t0``, ``values`` field name -> (N, k)
        and ``dropped`` the number of base times outside some field's span.

    Raises:
        ValueError: the fields' spans do not overlap in at least 2 times.
    """
    firsts = {n: s[0] for n, (s, _) in series.items()}
    lasts = {n: s[-1] for n, (s, _) in series.items()}
    lo, hi = max(firsts.values()), min(lasts.values())
    if base == "input":
        candidates = series[input_name][0]
        keep = (candidates >= lo) & (candidates <= hi)
        times = candidates[keep]
        dropped = int(candidates.size - times.size)
    else:  # the grid lo + k / rate, in stamp units (integer nanoseconds stay integers: exact comparisons)
        span = float(hi - lo) * scale if hi >= lo else -1.0
        n = int(np.floor(span * rate + 1e-9)) + 1 if span >= 0 else 0
        offsets = np.arange(n) / (rate * scale)
        if np.issubdtype(np.asarray(lo).dtype, np.integer):
            offsets = np.round(offsets).astype(np.int64)
        times = lo + offsets
        times = times[times <= hi]
        dropped = 0
    if times.size < 2:
        late = max(firsts, key=firsts.get)
        early = min(lasts, key=lasts.get)
        raise ValueError(
            f"the fields' samples overlap in {times.size} time(s): {late} starts at {firsts[late]} and "
            f"{early} ends at {lasts[early]} (stamp units); nothing is extrapolated"
        )
    t0 = times[0]
    rel = lambda s: (np.asarray(s) - t0).astype(np.float64) * scale  # noqa: E731 - exact for int ns
    t = rel(times)
    out = {}
    for name, (s, v) in series.items():
        v = np.asarray(v, dtype=np.float64).reshape(len(s), -1)
        if base == "input" and name == input_name:
            out[name] = v[keep]
        elif name in INPUT_FIELDS:
            out[name] = _hold(s, v, times)  # in stamp units: a sample at a grid time is that time's
        else:
            out[name] = _linear(rel(s), v, t)
    return t0, t, out, dropped
