"""Fuzz test of the command line (issue 11: "no traceback from the CLI, ever").

Hypothesis generates recordings (NPZ archives of arrays of random shapes, dtypes
and non-finite values; CSV text with random headers, cells, byte-order marks,
line endings and blank lines; JSON sidecars with random keys and values) and
argument lists for ``mecjax simulate``, ``identify``, ``demo`` and
``reproduce-paper``, and runs ``mecjax.cli.main(argv)`` in-process in a fresh
folder. Every run must end with exit status 0, 1 (bad data) or 2 (bad usage),
never an exception; stderr must hold no traceback and no "internal error"; a
failed run must leave the folder exactly as it was (no file created, none
changed), and no run may change an input file. Error messages must not show
NumPy reprs or name the file twice.

Sizes are bounded so the file runs in well under a minute: few examples per
test, derandomized (the same examples on every run, so CI is reproducible),
and every *valid* configuration that reaches a compiled simulation or fit is
one of a few fixed shapes, so that JAX compiles it once. Set
``MECJAX_FUZZ_EXAMPLES=500`` to search longer, with fresh random examples.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mecjax.cli import main
from mecjax.cli.demo import demo_recording_path
from mecjax.params import FIELDS

_DEEP = int(os.environ.get("MECJAX_FUZZ_EXAMPLES", "0"))


def fuzz(max_examples):
    """Hypothesis settings: ``max_examples`` derandomized examples (or ``MECJAX_FUZZ_EXAMPLES`` random ones)."""
    return settings(
        max_examples=_DEEP or max_examples,
        derandomize=not _DEEP,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
    )


# ----------------------------------------------------------------------
# Running the CLI


def _snapshot(folder: Path) -> dict:
    """Relative path -> bytes (``None`` for a folder) of everything under ``folder``, hidden files included."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for d in dirs:
            out[os.path.relpath(os.path.join(root, d), folder)] = None
        for f in files:
            p = os.path.join(root, f)
            out[os.path.relpath(p, folder)] = Path(p).read_bytes()
    return out


def run_cli(argv, folder: Path):
    """``mecjax.cli.main(argv)`` run in ``folder``: (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(folder), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:  # argparse: 2 for bad usage, 0 for --help
            code = 0 if exc.code is None else exc.code
    return code, out.getvalue(), err.getvalue()


def check_cli(argv, folder: Path, inputs=()):
    """Run ``argv`` in ``folder`` and assert the CLI's contract; returns (status, stdout, stderr).

    Any exception out of ``main`` (other than ``SystemExit``) fails the test:
    ``main`` must turn ``ValueError``, ``TypeError`` and ``OSError`` into status 1.
    """
    before = _snapshot(folder)
    originals = {name: (folder / name).read_bytes() for name in inputs if (folder / name).is_file()}
    code, out, err = run_cli(argv, folder)
    context = f"argv = {list(argv)}\nstderr:\n{err}"
    assert code in (0, 1, 2), f"exit status {code!r}\n{context}"
    assert "Traceback" not in err and "internal error" not in err, context
    if code != 0:
        assert re.search(r"^mecjax( \S+)?: (error|internal error): ", err, re.M), f"no error line\n{context}"
        assert "np.float64(" not in err and "np.int64(" not in err, context
        for name in inputs:
            assert f"{name}: {name}:" not in err, f"file named twice\n{context}"
        after = _snapshot(folder)
        assert after == before, f"a failed run changed the folder: {sorted(set(after) ^ set(before))}\n{context}"
    for name, data in originals.items():
        assert (folder / name).read_bytes() == data, f"input {name} changed\n{context}"
    return code, out, err


@contextlib.contextmanager
def work_folder():
    with tempfile.TemporaryDirectory(prefix="mecjax-fuzz-") as tmp:
        yield Path(tmp)


# ----------------------------------------------------------------------
# A valid base recording (the bundled demo's first second, plus consistent speed and pose)

BASE_N = 600  # 2.4 s at 250 Hz: longer than the default filter's start-up (200 samples at each end)
GEOMETRY = {"R": 0.035, "r": 0.015, "s_x": 0.095, "s_y": 0.158, "g": 9.81}
COLUMNS = {
    "t": ["t"],
    "tau": ["tau1", "tau2", "tau3", "tau4"],
    "phi": ["phi1", "phi2", "phi3", "phi4"],
    "phi_dot": ["phi_dot1", "phi_dot2", "phi_dot3", "phi_dot4"],
    "pose": ["x", "y", "beta"],
}


def _base_arrays() -> dict:
    with np.load(demo_recording_path()) as data:
        t, tau, phi = (np.array(data[k][:BASE_N]) for k in ("t", "tau", "phi"))
    phi_dot = np.gradient(phi, t, axis=0)
    pose = np.column_stack([0.01 * np.sin(t), 0.02 * t, 0.3 * t])
    return {"t": t, "tau": tau, "phi": phi, "phi_dot": phi_dot, "pose": pose}


BASE = _base_arrays()

NASTY_FLOATS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 0.0, -0.0, 1e4, -1.0, 57.29577951308232]
ARRAY_NAMES = list(COLUMNS) + ["phidot", "extra"]
DTYPES = ["float64", "float32", "float16", "int64", "int8", "uint8", "bool", "complex128", "U5", "S3",
          "datetime64[s]", "object"]


@st.composite
def mutated_arrays(draw):
    """The base arrays (maybe fewer rows, fewer groups), then up to three random edits."""
    n = draw(st.sampled_from([BASE_N] * 6 + [3, 2, 1, 0]))
    groups = draw(st.sets(st.sampled_from(["phi", "phi_dot", "pose"]), min_size=draw(st.sampled_from([1, 1, 1, 0]))))
    arrays = {k: np.array(v[:n]) for k, v in BASE.items() if k in ("t", "tau") or k in groups}
    for _ in range(draw(st.sampled_from([0, 1, 1, 1, 2, 3]))):
        op = draw(st.sampled_from(["drop", "add", "poke", "dtype", "reshape", "scale", "order", "random"]))
        name = draw(st.sampled_from(ARRAY_NAMES if op in ("add", "random") else list(arrays) or ["t"]))
        a = arrays.get(name)
        if op == "drop":
            arrays.pop(name, None)
        elif op == "add":  # float64 of a plausible shape, any values (NaN and infinities included)
            arrays[name] = draw(hnp.arrays(np.float64, st.sampled_from([(n,), (n, 4), (n, 3), (5,)])))
        elif op == "random":  # any dtype, any shape
            arrays[name] = draw(hnp.arrays(hnp.scalar_dtypes(), hnp.array_shapes(min_dims=0, max_dims=3, min_side=0,
                                                                                  max_side=6)))
        elif a is None or a.size == 0 or a.ndim == 0:
            continue
        elif op == "poke":
            a = np.array(a, dtype=np.float64)
            idx = tuple(draw(st.integers(0, s - 1)) for s in a.shape)
            a[idx] = draw(st.sampled_from(NASTY_FLOATS))
            arrays[name] = a
        elif op == "dtype":
            dtype = draw(st.sampled_from(DTYPES))
            try:
                with np.errstate(all="ignore"):
                    arrays[name] = a.astype(dtype)
            except (TypeError, ValueError):  # numpy cannot cast floats to this dtype
                pass
        elif op == "reshape":
            shape = draw(st.sampled_from([(a.size,), (a.shape[0], 1), (a.shape[0], 3), (a.shape[0], 5),
                                          (), (1,) + a.shape, (0, 4)]))
            arrays[name] = np.resize(a, shape)
        elif op == "scale":
            with np.errstate(all="ignore"):
                arrays[name] = a * draw(st.sampled_from([0.0, -1.0, 57.29577951308232, 1e6, 1e-9, 1e300]))
        elif op == "order":
            arrays[name] = a[::-1] if draw(st.booleans()) else np.repeat(a[:1], a.shape[0], axis=0)
    return arrays


def write_npz(path: Path, arrays: dict, how: str):
    if how == "savez":
        np.savez(path, **arrays)
    elif how == "compressed":
        np.savez_compressed(path, **arrays)
    elif how == "npy":
        with open(path, "wb") as fh:
            np.save(fh, arrays.get("tau", np.zeros(3)))
    elif how == "truncated":
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        path.write_bytes(buf.getvalue()[: len(buf.getvalue()) // 2])
    elif how == "text":
        path.write_text("t,tau1,tau2,tau3,tau4,phi1,phi2,phi3,phi4\n0,0,0,0,0,0,0,0,0\n")
    elif how == "empty":
        path.write_bytes(b"")


# JSON values of every kind, nested
JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**400), 10**400) | st.floats() | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=6,
)
NUMBERISH = st.sampled_from([0.035, 0.015, 0.095, 0.158, 9.81, 0.0, -0.1, 35.0, 9810.0, math.nan, math.inf, 10**400]) | JSON
NOISE_KEYS = ["torque_sd", "torque_sd_rel", "speed_sd", "roller_ripple", "torque_sd_total", "phi_sd",
              "encoder_counts", "n_rollers", "pose_sd"]


@st.composite
def sidecars(draw):
    """JSON text of a sidecar: mostly a valid geometry with random edits to keys, values and ``meta``."""
    kind = draw(st.sampled_from(["edit"] * 6 + ["json", "text", "absent"]))
    if kind == "absent":
        return None
    if kind == "json":
        return json.dumps(draw(JSON))
    if kind == "text":
        return draw(st.sampled_from(["", "{", "\ufeff" + json.dumps(GEOMETRY), '{"R": 0.035, "R": 0.04}',
                                     "[" * 5000 + "]" * 5000, json.dumps(GEOMETRY)[:-1]]))
    content = dict(GEOMETRY)
    for _ in range(draw(st.sampled_from([0, 0, 0, 1, 1, 2, 3]))):
        key = draw(st.sampled_from(list(GEOMETRY) + ["meta", "mass", ""]))
        if draw(st.booleans()) and key in content:
            del content[key]
        elif key == "meta":
            meta = {}
            for mkey in draw(st.sets(st.sampled_from(["truth", "noise", "hold", "notes", "x"]), max_size=3)):
                if mkey == "truth":
                    meta[mkey] = draw(st.dictionaries(st.sampled_from(FIELDS + ("m_pc",)), NUMBERISH, max_size=3) | JSON)
                elif mkey == "noise":
                    meta[mkey] = draw(st.dictionaries(st.sampled_from(NOISE_KEYS), NUMBERISH, max_size=3) | JSON)
                elif mkey == "hold":
                    meta[mkey] = draw(st.sampled_from([None, "zoh", "linear", "cubic", 1]))
                else:
                    meta[mkey] = draw(JSON)
            content["meta"] = draw(st.just(meta) | JSON)
        else:
            content[key] = draw(NUMBERISH)
    try:
        return json.dumps(content, allow_nan=True)
    except ValueError:  # an integer too long for json: write it by hand
        return "{" + ", ".join(f"{json.dumps(k)}: {v}" for k, v in content.items()) + "}"


def identify_argv(name, out="fit"):
    return ["identify", name, "--out", out, "--no-figures"]


def write_inputs(folder: Path, name: str, data_writer, sidecar: str | None):
    data_writer(folder / name)
    if sidecar is not None:
        (folder / name).with_suffix(".json").write_text(sidecar)


# ----------------------------------------------------------------------
# Recordings


@fuzz(40)
@given(arrays=mutated_arrays(), how=st.sampled_from(["savez"] * 6 + ["compressed", "npy", "truncated", "text", "empty"]),
       sidecar=sidecars())
def test_identify_survives_any_npz_recording(arrays, how, sidecar):
    with work_folder() as folder:
        write_inputs(folder, "rec.npz", lambda p: write_npz(p, arrays, how), sidecar)
        check_cli(identify_argv("rec.npz"), folder, inputs=["rec.npz", "rec.json"])


CELL_EDITS = ["", " ", "nan", "inf", "-inf", "1e999", "abc", "1,5", "0x1A", "1_000", "\x00", "\u00e9", "1e-400",
              '"1"', "  2  ", "'3'", "1.5.2", "--1", "\t"]


@st.composite
def csv_texts(draw):
    """(bytes of a CSV file, how it was made): the base table with random header, cell and line edits."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=200) | st.text(max_size=200).map(str.encode))
    n = draw(st.sampled_from([BASE_N, BASE_N, 3, 2, 1, 0]))
    groups = ["t", "tau"] + sorted(draw(st.sets(st.sampled_from(["phi", "phi_dot", "pose"]), min_size=1)))
    header = [c for g in groups for c in COLUMNS[g]]
    table = [[repr(float(v)) for v in row] for row in np.column_stack([BASE[g] for g in groups])[:n]]
    for _ in range(draw(st.sampled_from([0, 1, 1, 1, 2, 3]))):
        op = draw(st.sampled_from(["rename", "dup", "drop_col", "cell", "short_row", "long_row", "blank", "swap"]))
        if op == "rename":
            header[draw(st.integers(0, len(header) - 1))] = draw(
                st.sampled_from(["T", " t ", "tau5", "yaw", "", "\ufefft", "phi_dot", '"x"']) | st.text(max_size=4))
        elif op == "dup":
            header.append(draw(st.sampled_from(header)))
        elif op == "drop_col" and len(header) > 1:
            j = draw(st.integers(0, len(header) - 1))
            header.pop(j)
            table = [r[:j] + r[j + 1:] for r in table]
        elif table and op in ("cell", "short_row", "long_row", "swap"):
            i = draw(st.integers(0, len(table) - 1))
            if op == "cell" and table[i]:
                table[i][draw(st.integers(0, len(table[i]) - 1))] = draw(st.sampled_from(CELL_EDITS) | st.text(max_size=4))
            elif op == "short_row" and table[i]:
                table[i] = table[i][:-1]
            elif op == "long_row":
                table[i] = table[i] + ["0"]
            elif op == "swap" and i + 1 < len(table):
                table[i], table[i + 1] = table[i + 1], table[i]
        elif op == "blank" and table:
            table.insert(draw(st.integers(0, len(table))), [])
    sep = draw(st.sampled_from([",", ",", ",", ";", "\t", ", "]))
    newline = draw(st.sampled_from(["\n", "\n", "\r\n", "\r"]))
    text = newline.join(sep.join(r) for r in [header] + table) + draw(st.sampled_from([newline, "", newline * 3]))
    encoding = draw(st.sampled_from(["utf-8", "utf-8", "utf-8-sig", "utf-16", "latin-1"]))
    return text.encode(encoding, errors="replace")


@fuzz(40)
@given(data=csv_texts(), sidecar=sidecars())
def test_identify_survives_any_csv_recording(data, sidecar):
    with work_folder() as folder:
        write_inputs(folder, "rec.csv", lambda p: p.write_bytes(data), sidecar)
        check_cli(identify_argv("rec.csv"), folder, inputs=["rec.csv", "rec.json"])


# ----------------------------------------------------------------------
# Argument lists

BAD_NUMBERS = ["0", "-1", "nan", "inf", "-inf", "1e400", "abc", "", "1,5", "0x10", "--1"]
NASTY_ARGS = ["--bogus", "-x", "--", "--help", "--out", "", "\x00", "--overwrite", "--overwrite=1", "é"]


def flag_values(valid, extra=()):
    """A flag's value: one of ``valid`` (fixed, so JAX compiles once), a known bad one, or any short text."""
    return st.one_of(st.sampled_from(list(valid)), st.sampled_from(BAD_NUMBERS + list(extra)), st.text(max_size=4)).filter(
        lambda v: v not in ("--help", "-h"))


def flag_pair(flag, value, joined):
    """``[flag, value]``, or ``[flag=value]`` (how a value starting with '-' such as '-inf' gets through)."""
    return [f"{flag}={value}"] if joined else [flag, value]


SIMULATE_FLAGS = {
    # shape-changing options: one valid value each (0.2 s at 100 Hz, explicit Euler) or an invalid one
    "--duration": flag_values(["0.2"], ["0.205", "1e9"]),
    "--rate": flag_values(["100"], ["7", "1e-9"]),
    "--method": flag_values(["euler"], ["rk45", "RK4"]),
    "--model": flag_values(["rigid"], ["Rigid", "mujoco"]),
    "--scenario": flag_values(["excitation"], ["spin"]),
    "--torque-hold": flag_values(["function"], ["cubic"]),
    # options applied after the simulation (numpy): anything
    "--torque-noise-rel": st.floats().map(repr) | flag_values(["0.02"]),
    "--torque-noise-sd": st.floats().map(repr) | flag_values(["0.001"]),
    "--encoder-counts": st.integers(-5, 10**20).map(str) | flag_values(["4096"], ["1.5"]),
    "--speed-noise": st.floats().map(repr) | flag_values(["0.01"]),
    "--pose-noise": flag_values(["0.001", "0.001,0.001,0.01", "0,0,0"], ["1,2", "a,b,c", "1,2,3,4", "-1"]),
    "--roller-ripple": st.floats().map(repr) | flag_values(["0.001"]),
    "--n-rollers": st.integers(-3, 10**12).map(str) | flag_values(["8"]),
    "--record": flag_values(["phi", "pose", "phi,phi_dot,pose", "phi_dot"], [",", "speed", "phi,phi"]),
    "--seed": st.integers(-(10**30), 10**30).map(str) | flag_values(["0"]),
    "--params-json": st.sampled_from(["params.json", "missing.json", "."]),
}


@st.composite
def params_json(draw):
    """Content of a ``--params-json`` file: the paper's values, or values/structure that are invalid
    (valid changed values would make JAX compile the torque function again)."""
    kind = draw(st.sampled_from(["fields", "fields", "json", "text"]))
    if kind == "json":
        return json.dumps(draw(JSON))
    if kind == "text":
        return draw(st.sampled_from(["", "{", "[1, 2]", "{}", '{"m_p": 2.0}']))
    import mecjax

    paper = mecjax.RobotParams.paper()
    content = {}
    for key in draw(st.sets(st.sampled_from(FIELDS + ("bogus", "m_pc")), max_size=3)):
        content[key] = draw(st.sampled_from([float(getattr(paper, key, 1.0)), -1.0, math.nan, math.inf, "x",
                                             None, True, [1], 10**400, 0]))
    try:
        return json.dumps(content, allow_nan=True)
    except ValueError:
        return "{" + ", ".join(f"{json.dumps(k)}: {v}" for k, v in content.items()) + "}"


@st.composite
def simulate_argv(draw):
    out = draw(st.sampled_from(["run.npz", "run.csv", "run.NPZ", "run.txt", "run", "sub/run.npz", "existing.npz",
                                "adir.npz", ".npz", "run.npz/x.npz"]))
    # a short run (0.2 s at 100 Hz, Euler) unless a fuzzed flag below replaces a value (argparse keeps the last)
    argv = ["simulate", "--duration", "0.2", "--rate", "100", "--method", "euler"]
    argv += ["--out", out] if draw(st.integers(0, 9)) else []
    for flag in draw(st.lists(st.sampled_from(list(SIMULATE_FLAGS)), max_size=5, unique=True)):
        argv += flag_pair(flag, draw(SIMULATE_FLAGS[flag]), draw(st.booleans()))
    if draw(st.booleans()):
        argv.append("--overwrite")
    if draw(st.integers(0, 5)) == 0:
        argv.insert(draw(st.integers(1, len(argv))), draw(st.sampled_from(NASTY_ARGS)))
    return argv


def _simulate_folder(folder: Path, params_text: str):
    (folder / "existing.npz").write_bytes(b"an earlier run")
    (folder / "existing.json").write_text("{}")
    (folder / "adir.npz").mkdir()
    (folder / "params.json").write_text(params_text)
    return ["existing.npz", "existing.json", "params.json"]


@fuzz(40)
@given(argv=simulate_argv(), params_text=params_json())
def test_simulate_survives_any_arguments(argv, params_text):
    if "--overwrite" in argv and any(a in ("existing.npz",) for a in argv):
        argv = [a for a in argv if a != "--overwrite"]  # replacing an existing output is the output policy's test
    with work_folder() as folder:
        inputs = _simulate_folder(folder, params_text)
        check_cli(argv, folder, inputs=inputs)


IDENTIFY_FLAGS = {
    "--model": flag_values(["rigid", "paper"], ["Rigid"]),
    "--method": flag_values(["ls"], ["lsq", "OE"]),
    "--fix": flag_values(["m_pc=3.6", "I_k=5e-4", "f=0"], ["m_pc", "=3", "m_pc=abc", "bogus=1", "m_pc=nan",
                                                         "m_pc=-1", "m_p=2", "I_k=0"]),
    "--validate": st.sampled_from(["rec.npz", "missing.npz", "rec.json", "."]),
    "--cutoff": st.floats().map(repr) | flag_values(["5", "20"], ["200", "1e-9"]),
    "--filter": flag_values(["butterworth", "savgol", "none"], ["bessel"]),
    "--motion": flag_values(["auto", "phi", "phi_dot", "pose"], ["speed"]),
    "--segments": st.integers(-3, 10**6).map(str) | flag_values(["1"]),
    "--max-iter": st.integers(-3, 10**6).map(str) | flag_values(["5"]),
    "--R": st.floats().map(repr) | flag_values(["0.035"], ["35"]),
    "--r": st.floats().map(repr) | flag_values(["0.015"]),
    "--s-x": flag_values(["0.095"]),
    "--s-y": flag_values(["0.158"]),
    "--g": st.floats().map(repr) | flag_values(["9.81"], ["9810"]),
}


@st.composite
def identify_args(draw):
    recordings = draw(st.lists(st.sampled_from(["rec.npz", "rec.csv", "phi_only.npz", "missing.npz", "rec.json",
                                                "adir", "."]), min_size=0, max_size=2))
    out = draw(st.sampled_from(["fit", "fit", "newdir/fit", "rec.npz", "emptydir"]))
    argv = ["identify"] + recordings + (["--out", out] if draw(st.integers(0, 9)) else []) + ["--no-figures"]
    for flag in draw(st.lists(st.sampled_from(list(IDENTIFY_FLAGS)), max_size=4, unique=True)):
        argv += flag_pair(flag, draw(IDENTIFY_FLAGS[flag]), draw(st.booleans()))
    if draw(st.integers(0, 5)) == 0:
        argv.insert(draw(st.integers(1, len(argv))), draw(st.sampled_from(NASTY_ARGS)))
    return argv


def _identify_folder(folder: Path):
    np.savez(folder / "rec.npz", **BASE)
    (folder / "rec.json").write_text(json.dumps(GEOMETRY))
    table = np.column_stack([BASE[g] for g in COLUMNS])
    header = ",".join(c for g in COLUMNS for c in COLUMNS[g])
    np.savetxt(folder / "rec.csv", table, delimiter=",", header=header, comments="", fmt="%.17g")
    np.savez(folder / "phi_only.npz", t=BASE["t"], tau=BASE["tau"], phi=BASE["phi"])
    (folder / "phi_only.json").write_text(json.dumps(GEOMETRY))
    (folder / "adir").mkdir()
    (folder / "emptydir").mkdir()
    return ["rec.npz", "rec.json", "rec.csv", "phi_only.npz", "phi_only.json"]


@fuzz(40)
@given(argv=identify_args())
def test_identify_survives_any_arguments(argv):
    with work_folder() as folder:
        check_cli(argv, folder, inputs=_identify_folder(folder))


# demo and reproduce-paper run a full study when their arguments are valid (15-30 s): every list
# generated here holds at least one bad element, so each run must fail cleanly, touching nothing.


@st.composite
def demo_argv(draw):
    bad = draw(st.sampled_from([["--recording", "bad.npz"], ["--recording", "missing.npz"], ["--recording", "bad.csv"],
                                ["--recording", "adir"], ["--bogus"], ["--out"], ["--recording"], ["extra"]]))
    good = draw(st.lists(st.sampled_from([["--out", "demo_out"], ["--overwrite"], ["--out", "emptydir"]]), max_size=2))
    parts = draw(st.permutations([bad] + good))
    return ["demo"] + [a for p in parts for a in p]


@fuzz(20)
@given(argv=demo_argv(), arrays=mutated_arrays().filter(lambda a: not (set(a) >= {"t", "tau"}) or a["t"].size < 3),
       csv_data=csv_texts())
def test_demo_fails_cleanly_on_bad_flags_and_recordings(argv, arrays, csv_data):
    with work_folder() as folder:
        np.savez(folder / "bad.npz", **arrays)
        (folder / "bad.json").write_text(json.dumps(GEOMETRY))
        csv = csv_data if b"\x00" in csv_data or not csv_data.strip() else b"t,tau1\n" + csv_data
        (folder / "bad.csv").write_bytes(csv)
        (folder / "adir").mkdir()
        (folder / "emptydir").mkdir()
        code, _, _ = check_cli(argv, folder, inputs=["bad.npz", "bad.json", "bad.csv"])
        assert code in (1, 2)


REPRODUCE_FLAGS = {
    "--model": flag_values(["paper", "rigid"]),
    "--method": flag_values(["rk4", "euler"]),
    "--hold": flag_values(["function", "zoh"]),
    "--dt": flag_values(["0.001", "0.01"]),
    "--duration": flag_values(["0.5", "10"]),
    "--v-ust": st.floats().map(repr),
    "--c": st.floats().map(repr),
    "--t-r": st.floats().map(repr),
    "--t-h": st.floats().map(repr),
    "--alpha": st.floats().map(repr),
    "--beta0": st.floats().map(repr),
    "--sign": flag_values(["smooth", "exact"]),
    "--slope": st.floats().map(repr),
}
REPRODUCE_BAD = [["--dt", "0"], ["--dt", "-1e-3"], ["--dt", "nan"], ["--duration", "0"], ["--duration", "inf"],
                 ["--duration", "0.0105", "--dt", "0.001"], ["--model", "mujoco"], ["--method", "rk45"],
                 ["--hold", "cubic"], ["--sign", "sgn"], ["--bogus"], ["--dt"], ["--out", "afile.txt"]]


@st.composite
def reproduce_argv(draw):
    argv = ["reproduce-paper", "--out", draw(st.sampled_from(["study", "emptydir"])), "--no-figures"]
    for flag in draw(st.lists(st.sampled_from(list(REPRODUCE_FLAGS)), max_size=3, unique=True)):
        argv += flag_pair(flag, draw(REPRODUCE_FLAGS[flag]), draw(st.booleans()))
    return argv + draw(st.sampled_from(REPRODUCE_BAD))  # last: it overrides a valid value of the same flag


@fuzz(20)
@given(argv=reproduce_argv())
def test_reproduce_paper_fails_cleanly_on_bad_flags(argv):
    with work_folder() as folder:
        (folder / "emptydir").mkdir()
        (folder / "afile.txt").write_text("not a folder")
        code, _, _ = check_cli(argv, folder, inputs=["afile.txt"])
        assert code in (1, 2)
