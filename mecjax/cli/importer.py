"""``mecjax import``: a ROS 2 bag or a CSV log, by a mapping file, to a recording.

Examples::

    mecjax import run_2026_12_16/ --map robot.toml --out run.npz
    mecjax import run.mcap --map robot.yaml --out run.csv --overwrite
    mecjax import log.csv --map csv_map.toml --out run.npz
    mecjax import run_2026_12_16/ --list          # the bag's topics, types and joint names

The mapping file is explained field by field in ``docs/your-robot.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``import`` sub-command (``func=run``).

    Args:
        subparsers: the ``argparse`` sub-parsers action of ``mecjax``
            (``ArgumentParser.add_subparsers()``).

    Returns:
        The ``argparse.ArgumentParser`` of ``mecjax import``.
    """
    p = subparsers.add_parser(
        "import",
        help="turn a ROS 2 bag (sqlite3 or MCAP) or a CSV log into a recording, as a mapping file says",
        description=(
            "Read SOURCE (a rosbag2 folder, a .db3 or .mcap file, or a .csv file) as the mapping file MAP "
            "(TOML or YAML) says: which topics or columns feed which recording fields, the wheel order and "
            "signs, the units, the input kind, the motor constants and the geometry. Writes REC.npz or "
            "REC.csv with its sidecar REC.json (provenance under meta.import and meta.provenance)."
        ),
    )
    p.add_argument("source", metavar="SOURCE", help="the log: a rosbag2 folder, a .db3 / .mcap file, or a .csv file")
    p.add_argument("--map", metavar="MAP", help="the mapping file (.toml, .yaml or .yml); required unless --list")
    p.add_argument("--out", metavar="REC", help="output recording, ending in .npz or .csv; required unless --list")
    p.add_argument("--overwrite", action="store_true", help="replace an existing REC and its sidecar")
    p.add_argument("--list", action="store_true",
                   help="only list the bag's topics (type, message count, JointState names), to write the map")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Import the log that ``args`` name and write the recording; returns the exit status.

    Args:
        args: the parsed ``argparse.Namespace`` (``source``, ``map``,
            ``out``, ``overwrite``, ``list``, optionally ``quiet``).

    Returns:
        0 on success. A bad map or log raises ``ValueError`` (one line
        naming the file and the key, topic or column), an existing output
        :class:`~mecjax.outputs.OutputExistsError`; :func:`mecjax.cli.main`
        turns them into exit status 1 and 2. Stale rows are reported as a
        warning (on stderr) and kept in the recording.
    """
    from .. import recording
    from ..io import import_log, mapping
    from ..outputs import Outputs
    from . import provenance
    from .messages import warn
    from .progress import Stages

    if getattr(args, "list", False):
        return _list(args.source)
    missing = [flag for flag, value in (("--map", args.map), ("--out", args.out)) if not value]
    if missing:
        from ..outputs import UsageError

        raise UsageError(f"{' and '.join(missing)} required (or --list to see what the bag holds)")
    out = Path(args.out)
    if out.suffix.lower() not in (".npz", ".csv"):
        raise ValueError(f"--out must end in .npz or .csv, got {args.out!r}")
    source, map_path = Path(args.source), Path(args.map)
    if not source.exists():
        raise FileNotFoundError(f"no such log: {str(source)!r}")
    side = recording.sidecar_path(out)
    inputs = [map_path] + ([source] if source.is_file() else sorted(p for p in source.iterdir() if p.is_file()))
    outputs = Outputs([out, side], overwrite=args.overwrite, inputs=inputs)
    started = provenance.utc_now()
    stages = Stages("import", 3, quiet=getattr(args, "quiet", False))
    with stages, outputs:
        with stages.stage(f"reading the map {map_path}"):
            m = mapping.load(map_path)
        with stages.stage(f"reading {source}"):
            rec, report = import_log(source, m)
        meta = dict(rec.meta)
        meta["command"] = "mecjax import"
        # The map is hashed here; the log (perhaps gigabytes) once, under meta.import.sha256.
        meta["provenance"] = provenance.record(argv=getattr(args, "argv", None), inputs=[map_path], started=started)
        rec = rec.replace(meta=meta)
        with stages.stage("writing the recording"):
            recording.save(rec, outputs.path(out))
    if report["stale"].size:
        warn(
            args,
            f"{source}: {recording.describe_rows(report['stale'])} of {report['stale_rows_of']} (motion repeated "
            "while the inputs changed: the logger repeated a sample); they are kept, listed under "
            "meta.import.stale_rows",
        )
    for finding in _conventions(rec):
        warn(args, f"{source}: {finding}")
    dropped = report["dropped_samples"]
    print(
        f"wrote {out} and {side}: {rec.n} samples over {rec.duration:g} s (mean {rec.sample_rate:.4g} Hz"
        f"{'' if rec.is_uniform() else ', irregular'}), input {rec.input_kind}, groups {', '.join(rec.motion_groups)}, "
        f"from {report['format']}" + (f"; {dropped} input sample(s) outside the motion's span dropped" if dropped else "")
    )
    return 0


def _conventions(rec) -> list[str]:
    """What :func:`identification.conventions.check` finds in the imported recording (a flipped wheel sign,
    a swapped wheel order: warnings here, ``mecjax identify`` refuses them); nothing when the recording
    lacks what the check needs (its geometry, a uniform time base)."""
    try:
        from identification import conventions

        found = conventions.check(rec)
    except (ValueError, ImportError):
        return []
    return [f"{p} (check the map's wheels and signs; mecjax identify refuses this recording without --force)"
            for p in found.problems] + list(found.notes)


def _list(source) -> int:
    """Print each topic of the bag ``source``: name, type, messages, JointState names."""
    from ..io import bag

    for entry in bag.describe(source):
        names = f"  joints {', '.join(entry['names'])}" if "names" in entry else ""
        print(f"{entry['topic']}  {entry['type']}  {entry['messages']} messages{names}")
    return 0
