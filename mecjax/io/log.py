"""From a log (a ROS 2 bag or a CSV file) and a mapping to a :class:`~mecjax.recording.Recording`.

:func:`import_log` reads the mapped fields (:mod:`mecjax.io.bag` or
:mod:`mecjax.io.table`), converts them to SI and the paper's wheel order
and signs (:mod:`mecjax.io.mapping`, :mod:`mecjax.io.units`), puts them on
one time base (:mod:`mecjax.io.timebase`) and builds the recording, with
the provenance under ``meta["import"]``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from .. import recording
from . import bag, mapping as mapping_mod, table, timebase

__all__ = ["import_log", "read_recording", "source_sha256"]



def source_sha256(path) -> tuple[str, list]:
    """The SHA-256 of a log: of the file, or for a bag folder of its files in name order.

    Args:
        path: a file, or a rosbag2 folder.

    Returns:
        ``(hex digest, files)``: for a folder the digest of the
        concatenated ``name NUL sha256 LF`` lines of its files, and
        ``files`` a list of ``{"path", "bytes", "sha256"}`` per file.
    """
    path = Path(path)
    paths = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
    files = []
    for p in paths:
        h = hashlib.sha256()
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        files.append({"path": p.name if path.is_dir() else str(p), "bytes": p.stat().st_size, "sha256": h.hexdigest()})
    if not path.is_dir():
        return files[0]["sha256"], files
    total = hashlib.sha256("".join(f"{f['path']}\0{f['sha256']}\n" for f in files).encode())
    return total.hexdigest(), files


def _convert(field, values):
    """SI, the paper's signs; angles unwrapped where the map says so."""
    v = np.asarray(values, dtype=np.float64).reshape(len(values), -1) * np.asarray(field.factors) * np.asarray(field.signs)
    if field.unwrap:  # phi only
        v = np.unwrap(v, axis=0)
    if field.name == "pose":
        v[:, 2] = np.unwrap(v[:, 2])  # headings from quaternions or trackers wrap at pi
    return v


def import_log(source, mapping) -> tuple[recording.Recording, dict]:
    """Read a log as a mapping says and return the recording.

    Args:
        source: a rosbag2 folder, a ``.db3`` / ``.mcap`` file, or a ``.csv`` file.
        mapping: a :class:`~mecjax.io.mapping.Mapping`, or the path of a mapping file.

    Returns:
        ``(rec, report)``: the :class:`~mecjax.recording.Recording` (its
        ``meta["import"]`` holds ``source``, ``format``, ``sha256``,
        ``files``, ``map``, ``time_base``, ``t0``, ``dropped_samples``,
        ``stale_rows`` (1-based) and ``stale_rows_of`` (which rows those
        are: a CSV file resampled to a rate grid has them counted in the
        file, before resampling; otherwise in the recording), and
        ``report``, the same dict plus ``stale`` (the 0-based stale row
        indices) for messages.

    Raises:
        FileNotFoundError: no such source or mapping file.
        ValueError: a bad map, a bad log or an invalid recording, in one
            line naming the file and the key, topic or column.
    """
    source = Path(source)
    if not isinstance(mapping, mapping_mod.Mapping):
        mapping = mapping_mod.load(mapping)
    if not source.exists():
        raise FileNotFoundError(f"no such log: {str(source)!r}")
    is_bag = bag.is_bag(source)
    kinds = {f.topic is not None for f in mapping.fields.values()}
    if is_bag and False in kinds:
        raise ValueError(f"{source} is a ROS 2 bag, but the map gives CSV columns (fields.*.columns); give topics")
    if not is_bag and source.suffix.lower() != ".csv":
        raise ValueError(f"{source}: not a ROS 2 bag (a folder with metadata.yaml, a .db3 or .mcap file) or a .csv file")
    if not is_bag and True in kinds:
        raise ValueError(f"{source} is a CSV file, but the map gives bag topics (fields.*.topic); give columns")
    if is_bag:
        csv_keys = [k for k in ("column", "unit") if k in (mapping.raw.get("time") or {})]
        if csv_keys:
            raise ValueError(f"time.{csv_keys[0]}: only for CSV logs; {source} is a ROS 2 bag (stamps in ns)")
    elif mapping.stamp != "header" or "stamp" in (mapping.raw.get("time") or {}):
        raise ValueError(f"time.stamp: only for ROS 2 bags; {source} is a CSV file (its times are time.column)")
    main_input = mapping.input_kind  # the field whose stamps are the time base ("duty", not "voltage")
    if is_bag:
        samples, info = bag.read(source, mapping)
        scale, fmt = 1e-9, f"rosbag2 ({info['storage']})"
        series = {}
        for name, (st, vals) in samples.items():
            f = mapping.fields[name]
            st, vals = timebase.sort_stamps(st, vals, f"{source}: topic {f.topic!r} (fields.{name})")
            series[name] = (st, _convert(f, vals))
    else:
        names = [mapping.time_column] + [c for f in mapping.fields.values() for c in f.columns]
        cols = table.read_columns(source, list(dict.fromkeys(names)))
        t = cols[mapping.time_column] * mapping.time_factor
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise ValueError(
                f"{source}: column {mapping.time_column!r} must be strictly increasing: row {i + 1} "
                f"(line {i + 2}) is not later than row {i} (line {i + 1})"
            )
        scale, fmt, info = 1.0, "csv", {}
        series = {name: (t, _convert(f, np.column_stack([cols[c] for c in f.columns])))
                  for name, f in mapping.fields.items()}
    try:
        t0, t, values, dropped = timebase.align(series, main_input, mapping.time_base, mapping.rate, scale)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    arrays = {}
    for name, v in values.items():
        arrays[name] = v[:, 0] if name in ("voltage", "yaw_rate") else v
    sha, files = source_sha256(source)
    scheme = (
        f"the {main_input} samples' own times" if mapping.time_base == "input"
        else f"a uniform {mapping.rate:g} Hz grid"
    ) + "; motion interpolated linearly, other inputs held (zero-order), nothing extrapolated"
    report = {
        "source": str(source),
        "format": fmt,
        "sha256": sha,
        "files": files,
        "map": mapping.raw,
        "time_base": scheme,
        "stamp": mapping.stamp if is_bag else f"column {mapping.time_column!r}",
        "t0": int(t0) if is_bag else float(t0),
        "t0_unit": "ns" if is_bag else "s",
        "dropped_samples": dropped,
    }
    if info:
        report["topics"] = info["topics"]
    meta = dict(mapping.meta)
    meta.setdefault("hold", "zoh")
    meta["import"] = report
    try:
        rec = recording.Recording(t=t, **arrays, geometry=dict(mapping.geometry), motor=dict(mapping.motor),
                                  meta=meta, source=str(source))
    except ValueError as exc:
        raise ValueError(f"{exc} (after applying the map's units and signs)") from None
    if not is_bag and mapping.time_base == "rate":
        # A logger's repeated rows are rows of its file: look for them before resampling smears them.
        raw = {name: (v[:, 0] if name in ("voltage", "yaw_rate") else v) for name, (_, v) in series.items()}
        t_raw = series[main_input][0]
        stale = recording.stale_rows(recording.Recording(t=t_raw - t_raw[0], **raw, source=str(source)))
        report["stale_rows_of"] = "the CSV file's data rows (row k is line k + 1), before resampling"
    else:
        stale = recording.stale_rows(rec)
        report["stale_rows_of"] = "the recording's rows" + (" (row k is line k + 1 of the CSV file)" if not is_bag else "")
    report["stale_rows"] = [int(k) + 1 for k in stale]
    rec = rec.replace(meta={**rec.meta, "import": report})
    return rec, {**report, "stale": stale}


def read_recording(source, map=None) -> recording.Recording:  # noqa: A002 - the CLI's --map
    """A recording from a recording file, or from a log with its mapping file.

    For commands that take either (``mecjax identify REC.npz`` or
    ``mecjax identify run/ --map robot.toml``).

    Args:
        source: a recording (``.npz``/``.csv`` with its sidecar) when ``map`` is
            ``None``; else a log that :func:`import_log` reads.
        map: the mapping file, or ``None``.

    Returns:
        The :class:`~mecjax.recording.Recording` (stale rows, if any, are
        listed under ``meta["import"]["stale_rows"]``).
    """
    if map is None:
        return recording.load(source)
    return import_log(source, map)[0]
