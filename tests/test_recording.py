"""Recording: validation (each bad case names field, row, column), and
.npz/.csv round trips with the JSON sidecar."""

import json
import math

import numpy as np
import pytest

from mecjax import recording
from mecjax.recording import Recording, load, save, sidecar_path

GEOMETRY = dict(R=0.035, r=0.015, s_x=0.095, s_y=0.158, g=9.81)


def make(n=6, groups=("phi", "phi_dot", "pose"), **changes):
    rng = np.random.default_rng(0)
    t = np.arange(n) * 1e-3
    arrays = dict(
        t=t,
        tau=rng.normal(size=(n, 4)),
        phi=np.cumsum(rng.uniform(-0.1, 0.1, size=(n, 4)), axis=0),
        phi_dot=rng.normal(size=(n, 4)),
        pose=rng.normal(size=(n, 3)),
    )
    arrays = {k: v for k, v in arrays.items() if k in ("t", "tau") + tuple(groups)}
    kwargs = dict(arrays, geometry=dict(GEOMETRY), meta={"notes": "test", "truth": {"m_p": 2.0}})
    kwargs.update(changes)
    return Recording(**kwargs)


def assert_same(a: Recording, b: Recording):
    for name in ("t", "tau", "phi", "phi_dot", "pose"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.geometry == b.geometry
    assert a.meta == b.meta


# ----------------------------------------------------------------------
# The type


def test_properties_and_copies():
    src = np.arange(5) * 0.01
    rec = make(5, groups=("phi",), t=src)
    assert rec.n == 5
    assert rec.sample_rate == pytest.approx(100.0)
    assert rec.dt == pytest.approx(0.01)
    assert rec.groups == ("phi",)
    assert rec.known_params() == GEOMETRY
    assert rec.t.dtype == np.float64
    # The recording owns read-only copies: the caller's array is not aliased.
    src[0] = -1.0
    assert rec.t[0] == 0.0
    with pytest.raises(ValueError):
        rec.t[0] = 1.0
    rec.known_params()["R"] = 99.0
    assert rec.geometry["R"] == GEOMETRY["R"]


def test_slice_keeps_rows_in_order():
    rec = make(8)
    part = rec.slice(2, 6)
    np.testing.assert_array_equal(part.t, rec.t[2:6])
    np.testing.assert_array_equal(part.phi, rec.phi[2:6])
    assert part.geometry == rec.geometry


def test_unwrapped_pose_removes_2pi_jumps():
    n = 50
    beta_true = np.linspace(0, 3 * np.pi, n)
    pose = np.zeros((n, 3))
    pose[:, 2] = np.angle(np.exp(1j * beta_true))  # wrapped to (-pi, pi]
    rec = make(n, groups=("pose",), pose=pose)
    np.testing.assert_allclose(rec.unwrapped_pose()[:, 2], beta_true, atol=1e-12)
    assert np.array_equal(rec.pose[:, 2], pose[:, 2])  # the data itself untouched


# ----------------------------------------------------------------------
# Validation errors


@pytest.mark.parametrize(
    "t, pattern",
    [
        ([0.0, 0.1, 0.1, 0.3], r"strictly increasing: row 3 \(t = 0\.1 s\) is a duplicate of row 2 \(t = 0\.1 s\)"),
        ([0.0, 0.2, 0.1, 0.3], r"strictly increasing: row 3 \(t = 0\.1 s\) is earlier than row 2 \(t = 0\.2 s\)"),
    ],
)
def test_bad_time(t, pattern):
    with pytest.raises(ValueError, match=pattern):
        make(4, t=np.array(t))


@pytest.mark.parametrize("field, row, col, colname", [("tau", 3, 2, "tau3"), ("phi_dot", 1, 0, "phi_dot1"), ("pose", 4, 2, "beta")])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_names_field_row_column(field, row, col, colname, bad):
    rec = make(6)
    arr = np.array(getattr(rec, field))
    arr[row, col] = bad
    with pytest.raises(ValueError, match=rf"Recording\.{field}: row {row + 1}, column {col + 1} \({colname}\) is {bad}"):
        make(6, **{field: arr})


def test_non_finite_time():
    t = np.arange(5) * 1e-3
    t[3] = np.nan
    with pytest.raises(ValueError, match=r"Recording\.t: row 4 is nan"):
        make(5, t=t)


@pytest.mark.parametrize(
    "field, shape, pattern",
    [
        ("tau", (6, 3), r"tau must have shape \(N, 4\) = \(6, 4\), got \(6, 3\)"),
        ("phi", (5, 4), r"phi has 5 rows but t has 6: expected shape \(6, 4\), got \(5, 4\)"),
        ("pose", (6, 4), r"pose must have shape \(N, 3\) = \(6, 3\), got \(6, 4\)"),
        ("phi_dot", (6,), r"phi_dot must have shape \(N, 4\) = \(6, 4\), got \(6,\)"),
    ],
)
def test_wrong_shapes(field, shape, pattern):
    with pytest.raises(ValueError, match=pattern):
        make(6, **{field: np.zeros(shape)})


def test_time_shape_and_length():
    with pytest.raises(ValueError, match=r"t must have shape \(N,\), got \(6, 1\)"):
        make(6, t=np.zeros((6, 1)))
    with pytest.raises(ValueError, match="at least 2 samples"):
        Recording(np.zeros(1), np.zeros((1, 4)), phi=np.zeros((1, 4)))


def test_missing_motion_groups():
    with pytest.raises(ValueError, match="at least one motion group"):
        make(6, groups=())


def test_wheel_angles_in_degrees_are_rejected():
    # A wheel at 100 rad/s logged at 1 kHz in degrees: 0.1 rad = 5.73 deg
    # per sample, read as 5.73 rad, a jump of more than pi.
    n = 10
    t = np.arange(n) * 1e-3
    phi = np.zeros((n, 4))
    phi[:, 1] = np.rad2deg(np.arange(n) * 0.1)  # 0.1 rad per sample, logged in degrees
    with pytest.raises(ValueError, match=r"wheel 2 \(phi2\) jumps by 5\.73 rad between row 1 and row 2"):
        make(n, t=t, phi=phi)
    # The same motion in radians is accepted, unchanged.
    rec = make(n, t=t, phi=np.deg2rad(phi))
    np.testing.assert_array_equal(rec.phi, np.deg2rad(phi))


def test_impossible_speed_at_1khz_is_rejected():
    n = 5
    phi = np.zeros((n, 4))
    phi[3:, 3] = 4.0  # 4 rad in 1 ms = 4000 rad/s, a jump of more than pi
    with pytest.raises(ValueError, match=r"wheel 4 \(phi4\) jumps by 4 rad between row 3 and row 4"):
        make(n, phi=phi)


def test_wheel_speed_bound():
    w = np.zeros((6, 4))
    w[2, 1] = 2.0e4
    with pytest.raises(ValueError, match=r"phi_dot: row 3, column 2 \(phi_dot2\) is 2e\+04 rad/s"):
        make(6, phi_dot=w)


@pytest.mark.parametrize(
    "key, value, pattern",
    [
        ("R", 35.0, r"geometry\['R'\] = 35.0 m is implausibly large .* millimetres"),
        ("s_y", 158.0, r"geometry\['s_y'\] = 158.0 m is implausibly large"),
        ("r", 15.0, r"geometry\['r'\] = 15.0 m is implausibly large"),
        ("g", 9810.0, r"geometry\['g'\] = 9810.0 m/s\^2 is implausibly large"),
        ("R", 0.0, r"geometry\['R'\] must be positive"),
        ("s_x", -0.1, r"geometry\['s_x'\] must be positive"),
        ("r", -0.01, r"geometry\['r'\] \(roller radius\) must be non-negative"),
        ("g", math.nan, r"geometry\['g'\] must be finite"),
        ("mass", 1.0, r"unknown key 'mass'"),
        ("R", "abc", r"geometry\['R'\] must be a number"),
    ],
)
def test_bad_geometry(key, value, pattern):
    geometry = dict(GEOMETRY)
    geometry[key] = value
    with pytest.raises(ValueError, match=pattern):
        make(6, geometry=geometry)


def test_partial_geometry_is_allowed():
    rec = make(6, geometry=dict(R=0.035))
    assert rec.known_params() == {"R": 0.035}


# ----------------------------------------------------------------------
# Files


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
@pytest.mark.parametrize("groups", [("phi", "phi_dot", "pose"), ("phi",), ("pose",), ("phi_dot", "pose")])
def test_round_trip(tmp_path, suffix, groups):
    rec = make(7, groups=groups)
    path = tmp_path / f"run{suffix}"
    save(rec, path)
    assert sidecar_path(path).exists()
    side = json.loads(sidecar_path(path).read_text())
    assert {k: side[k] for k in GEOMETRY} == GEOMETRY
    assert side["meta"] == rec.meta
    back = load(path)
    assert_same(rec, back)  # bit-exact, also through CSV text


def test_csv_header_and_columns(tmp_path):
    rec = make(3, groups=("phi", "pose"))
    path = tmp_path / "run.csv"
    save(rec, path)
    lines = path.read_text().splitlines()
    assert lines[0] == "t,tau1,tau2,tau3,tau4,phi1,phi2,phi3,phi4,x,y,beta"
    assert len(lines) == 4


def test_csv_any_column_order(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("tau4,tau3,tau2,tau1,t,x,y,beta\n4,3,2,1,0,0,0,0\n8,7,6,5,0.5,1,1,1\n")
    rec = load(path)
    np.testing.assert_array_equal(rec.tau, [[1, 2, 3, 4], [5, 6, 7, 8]])
    np.testing.assert_array_equal(rec.t, [0, 0.5])
    assert rec.groups == ("pose",)
    assert rec.geometry == {}  # no sidecar: no geometry


def test_metadata_with_numpy_values(tmp_path):
    rec = make(4, meta={"dt": np.float64(1e-3), "coeffs": np.ones((2, 2)), "n": np.int64(3)})
    path = tmp_path / "run.npz"
    save(rec, path)
    assert load(path).meta == {"dt": 1e-3, "coeffs": [[1.0, 1.0], [1.0, 1.0]], "n": 3}


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_save_refuses_to_overwrite(tmp_path, suffix):
    rec = make(4)
    path = tmp_path / f"run{suffix}"
    save(rec, path)
    before = path.read_bytes(), sidecar_path(path).read_bytes()
    with pytest.raises(FileExistsError, match="overwrite"):
        save(make(5), path)
    assert (path.read_bytes(), sidecar_path(path).read_bytes()) == before
    save(make(5), path, overwrite=True)
    assert load(path).n == 5


def test_save_refuses_when_only_the_sidecar_exists(tmp_path):
    path = tmp_path / "run.csv"
    sidecar_path(path).write_text("{}")
    with pytest.raises(FileExistsError, match=r"run\.json"):
        save(make(4), path)
    assert not path.exists()
    assert sidecar_path(path).read_text() == "{}"


def test_save_leaves_nothing_on_failure(tmp_path):
    rec = make(4, meta={"bad": object()})
    path = tmp_path / "run.npz"
    with pytest.raises(ValueError, match="cannot be written to JSON"):
        save(rec, path)
    assert list(tmp_path.iterdir()) == []


def test_bad_suffix_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match=r"\.npz or \.csv"):
        save(make(4), tmp_path / "run.txt")
    with pytest.raises(ValueError, match=r"\.npz or \.csv"):
        load(tmp_path / "run.h5")
    with pytest.raises(FileNotFoundError, match="no such recording"):
        load(tmp_path / "absent.npz")


def write_csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")


BASE = ["t", "tau1", "tau2", "tau3", "tau4"]


@pytest.mark.parametrize(
    "header, rows, pattern",
    [
        (BASE + ["phi1", "phi2", "phi3"], [[0, 0, 0, 0, 0, 0, 0, 0]] * 2, r"phi group is only partly present .* lacks \['phi4'\]"),
        (["t", "tau1", "tau2", "tau3", "x", "y", "beta"], [[0] * 7] * 2, r"missing required column\(s\) \['tau4'\]"),
        (BASE + ["x", "y", "yaw"], [[0] * 8] * 2, r"unknown column 'yaw'"),
        (BASE + ["x", "y", "beta", "x"], [[0] * 9] * 2, r"column 'x' appears twice"),
        (BASE, [[0] * 5, [1] * 5], r"at least one motion group"),
        (BASE + ["x", "y", "beta"], [[0] * 8, [1] * 7], r"line 3 \(row 2\) has 7 values, expected 8"),
        (BASE + ["x", "y", "beta"], [[0] * 8, [1, 0, 0, "abc", 0, 0, 0, 0]], r"line 3 \(row 2\), column tau3: cannot read 'abc'"),
        (BASE + ["x", "y", "beta"], [[0] * 8, [1, 0, 0, "nan", 0, 0, 0, 0]], r"Recording\.tau: row 2 \(line 3\), column 3 \(tau3\) is nan"),
        (BASE + ["x", "y", "beta"], [[0] * 8, [0] * 8], r"row 2 \(line 3\) .* duplicate of row 1 \(line 2\)"),
        (BASE + ["x", "y", "beta"], [], r"no data rows"),
    ],
)
def test_bad_csv(tmp_path, header, rows, pattern):
    path = tmp_path / "bad.csv"
    write_csv(path, header, rows)
    with pytest.raises(ValueError, match=pattern):
        load(path)


def test_bad_npz(tmp_path):
    path = tmp_path / "bad.npz"
    np.savez(path, t=np.arange(3.0), tau=np.zeros((3, 4)), phidot=np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"unknown array\(s\) \['phidot'\]"):
        load(path)
    np.savez(path, t=np.arange(3.0), phi=np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"missing the required array 'tau'"):
        load(path)
    np.savez(path, t=np.arange(3.0), tau=np.zeros((3, 4)), pose=np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"bad\.npz: Recording\.pose must have shape"):
        load(path)
    path.write_bytes(b"PK\x03\x04 a damaged zip archive")
    with pytest.raises(ValueError, match="cannot read as .npz"):
        load(path)


@pytest.mark.parametrize(
    "content, pattern",
    [
        (b"t,tau1\n0,1\n", r"x\.npz: is a text file, not an \.npz archive .*; a CSV recording must be named \.csv$"),
        (b"", r"x\.npz: the file is empty, expected an \.npz archive"),
        (b"\x00\x01\x02\xff\xfe binary", r"x\.npz: is not a zip archive, not an \.npz archive"),
        (None, r"x\.npz: is a single \.npy array, not an \.npz archive"),
    ],
)
def test_a_file_that_is_not_an_npz_archive_says_what_it_is(tmp_path, content, pattern):
    path = tmp_path / "x.npz"
    if content is None:
        with open(path, "wb") as fh:
            np.save(fh, np.zeros((3, 5)))
    else:
        path.write_bytes(content)
    with pytest.raises(ValueError, match=pattern) as info:
        load(path)
    assert "pickle" not in str(info.value)


def test_object_arrays_in_an_npz_are_refused_by_name(tmp_path):
    path = tmp_path / "obj.npz"
    np.savez(path, t=np.arange(3.0), tau=np.array([[None] * 4] * 3, dtype=object), phi=np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"obj\.npz: the array 'tau' holds Python objects"):
        load(path)


@pytest.mark.parametrize(
    "dtype, values", [("U3", "1.5"), (bool, True), (complex, 1 + 2j), ("datetime64[s]", 0)]
)
def test_arrays_that_are_not_real_numbers_are_refused(tmp_path, dtype, values):
    # np.float64 would turn "1.5" into 1.5, True into 1.0 and drop the imaginary part: refused instead.
    path = tmp_path / "typed.npz"
    np.savez(path, t=np.arange(3.0), tau=np.full((3, 4), values, dtype=dtype), phi=np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"typed\.npz: Recording\.tau must hold real numbers .* got an array of dtype"):
        load(path)
    integers = np.arange(12).reshape(3, 4) // 4  # integers are numbers: accepted, as floats
    rec = Recording(np.arange(3), integers, phi=np.zeros((3, 4), np.float32))
    assert rec.t.dtype == rec.tau.dtype == rec.phi.dtype == np.float64
    np.testing.assert_array_equal(rec.tau, integers)


@pytest.mark.parametrize(
    "content, pattern",
    [
        ("{not json", "not valid JSON"),
        ('[1, 2]', "expected a JSON object"),
        ('{"R": 0.035, "mass": 3}', r"unknown key\(s\) \['mass'\]"),
        ('{"R": "35 mm"}', r"'R' must be a number \[m\]"),
        ('{"R": 35}', r"geometry\['R'\] = 35.0 m is implausibly large"),
        ('{"R": 0.035, "meta": [1]}', "'meta' must be a JSON object"),
    ],
)
def test_bad_sidecar(tmp_path, content, pattern):
    path = tmp_path / "run.npz"
    save(make(4), path)
    sidecar_path(path).write_text(content)
    with pytest.raises(ValueError, match=pattern):
        load(path)


def test_constants_match_the_contract():
    assert recording.CSV_COLUMNS["pose"] == ("x", "y", "beta")
    assert recording.GEOMETRY_KEYS == ("R", "r", "s_x", "s_y", "g")
    assert recording.MOTION_GROUPS == ("phi", "phi_dot", "pose")


def test_csv_blank_lines(tmp_path):
    path = tmp_path / "run.csv"
    path.write_text("t,tau1,tau2,tau3,tau4,x,y,beta\n0,0,0,0,0,0,0,0\n1,0,0,0,0,0,0,0\n\n\n")
    assert load(path).n == 2  # trailing blank lines are fine
    path.write_text("t,tau1,tau2,tau3,tau4,x,y,beta\n0,0,0,0,0,0,0,0\n\n1,0,0,0,0,0,0,0\n")
    with pytest.raises(ValueError, match="line 3 is empty, between data rows"):
        load(path)


@pytest.mark.parametrize("factor, name", [(180 / np.pi, "deg/s"), (60 / (2 * np.pi), "rpm"), (-1.0, "flipped sign")])
def test_wheel_speeds_in_other_units_than_the_angles(factor, name):
    n = 200
    t = np.arange(n) * 1e-3
    w = 8.0 * np.sin(2 * np.pi * 2.0 * t)[:, None] * np.array([1.0, -1.0, 0.5, 2.0])
    phi = np.cumsum(w, axis=0) * 1e-3
    ok = make(n, t=t, phi=phi, phi_dot=w)  # consistent: accepted
    np.testing.assert_array_equal(ok.phi_dot, w)
    with pytest.raises(ValueError, match=r"phi_dot is not the rate of Recording\.phi"):
        make(n, t=t, phi=phi, phi_dot=w * factor)


def _good_arrays(n=6):
    rec = make(n)
    return {k: np.array(v) for k, v in rec.arrays().items()}


def _bad_cases():
    def edit(field, fn):
        def apply(a):
            a[field] = fn(a[field])
            return a
        return apply

    def setitem(field, idx, value):
        def fn(x):
            x = np.array(x)
            x[idx] = value
            return x
        return edit(field, fn)

    return [
        # <k>: row k (1-based); in a CSV file also its line, k + 1 (line 1 is the header)
        ("t duplicate", setitem("t", 3, 2e-3), None, r"Recording\.t must be strictly increasing: <4> .* duplicate of <3>"),
        ("t decreasing", setitem("t", 4, 1e-3), None, r"<5> .* earlier than <4>"),
        ("tau nan", setitem("tau", (2, 1), np.nan), None, r"Recording\.tau: <3>, column 2 \(tau2\) is nan"),
        ("pose inf", setitem("pose", (5, 0), np.inf), None, r"Recording\.pose: <6>, column 1 \(x\) is inf"),
        ("phi degrees", edit("phi", lambda x: np.rad2deg(x) * 50), None, r"Recording\.phi: wheel \d \(phi\d\) jumps by"),
        ("speed", setitem("phi_dot", (1, 3), -5e4), None, r"phi_dot: <2>, column 4 \(phi_dot4\) is -5e\+04 rad/s"),
        ("no motion", lambda a: {"t": a["t"], "tau": a["tau"]}, None, "at least one motion group"),
        ("geometry mm", None, {"R": 35.0}, r"geometry\['R'\] = 35.0 m is implausibly large"),
        ("geometry negative", None, {"s_y": -0.158}, r"geometry\['s_y'\] must be positive"),
        ("geometry zero", None, {"s_x": 0.0}, r"geometry\['s_x'\] must be positive"),
    ]


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
@pytest.mark.parametrize("case", _bad_cases(), ids=lambda c: c[0])
def test_bad_files_name_the_file_field_and_row(tmp_path, suffix, case):
    _, change, geometry, pattern = case
    arrays = _good_arrays()
    if change is not None:
        arrays = change(arrays)
    path = tmp_path / f"bad{suffix}"
    if suffix == ".npz":
        np.savez(path, **arrays)
    else:
        fields = [f for f in ("t", "tau", "phi", "phi_dot", "pose") if f in arrays]
        header = ",".join(c for f in fields for c in recording.CSV_COLUMNS[f])
        np.savetxt(path, np.column_stack([arrays[f] for f in fields]), delimiter=",", header=header, comments="", fmt="%.17g")
    side = dict(GEOMETRY)
    side.update(geometry or {})
    sidecar_path(path).write_text(json.dumps(side))
    for k in range(1, 8):
        pattern = pattern.replace(f"<{k}>", rf"row {k} \(line {k + 1}\)" if suffix == ".csv" else f"row {k}")
    with pytest.raises(ValueError, match=pattern) as info:
        load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and message.count(path.name) == 1  # the file named once


@pytest.mark.parametrize(
    "arrays, pattern",
    [
        (dict(tau=np.zeros((6, 3))), r"tau must have shape \(N, 4\) = \(6, 4\), got \(6, 3\)"),
        (dict(phi=np.zeros((5, 4))), r"phi has 5 rows but t has 6: expected shape \(6, 4\), got \(5, 4\)"),
        (dict(pose=np.zeros((6, 3, 1))), r"pose must have shape \(N, 3\) = \(6, 3\), got \(6, 3, 1\)"),
        (dict(t=np.zeros((6, 2))), r"t must have shape \(N,\), got \(6, 2\)"),
    ],
)
def test_bad_shapes_in_npz_files(tmp_path, arrays, pattern):
    good = _good_arrays()
    good.update(arrays)
    path = tmp_path / "bad.npz"
    np.savez(path, **good)
    with pytest.raises(ValueError, match=pattern):
        load(path)


# ----------------------------------------------------------------------
# Input as users write it (issue 11): encodings, messages for humans


CSV_TEXT = "t,tau1,tau2,tau3,tau4,phi1,phi2,phi3,phi4\n0,0.1,0.2,0.3,0.4,0,0,0,0\n0.01,0.1,0.2,0.3,0.4,0.01,0.02,0.03,0.04\n"


def test_utf8_csv_and_sidecar_with_a_byte_order_mark_are_read(tmp_path):
    # Excel's "CSV UTF-8" starts the file with the BOM EF BB BF; Windows editors do the same to JSON.
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + CSV_TEXT.encode())
    sidecar_path(path).write_bytes(b"\xef\xbb\xbf" + json.dumps(GEOMETRY).encode())
    rec = load(path)
    np.testing.assert_array_equal(rec.t, [0.0, 0.01])
    np.testing.assert_array_equal(rec.tau[1], [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(rec.phi[1], [0.01, 0.02, 0.03, 0.04])
    assert rec.geometry == GEOMETRY


@pytest.mark.parametrize(
    "data, pattern",
    [
        (CSV_TEXT.encode("utf-16"), r"u16\.csv: the CSV file is UTF-16 encoded; save it as UTF-8"),
        (CSV_TEXT.encode() + b"0.02,\xff,0,0,0,0,0,0,0\n", r"u16\.csv: the CSV file is not UTF-8 text \(byte 0xff on line 4\); save it as UTF-8"),
        (CSV_TEXT.encode() + b'0.02,"1\n2",0,0,0,0,0,0,0\n', r"line 5 \(row 3\), column tau1: cannot read '1\\n2' as a number"),
        (b"t,tau1,tau2,tau3,tau4,phi1,phi2,phi3,phi4,\n0,0,0,0,0,0,0,0,0,\n", r"an empty column name \(column 10\) in the header"),
        (CSV_TEXT.replace(",", ";").encode(), r"the header is separated by semicolons, not commas"),
        (CSV_TEXT.replace(",", "\t").encode(), r"the header is separated by tabs, not commas"),
    ],
)
def test_csv_that_is_not_plain_utf8_numbers(tmp_path, data, pattern):
    path = tmp_path / "u16.csv"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=pattern):
        load(path)


def test_messages_show_plain_numbers_and_name_the_file_once(tmp_path):
    t = np.array([0.0, 0.1, 0.2, 0.2])
    path = tmp_path / "dup.npz"
    np.savez(path, t=t, tau=np.zeros((4, 4)), phi=np.zeros((4, 4)))
    with pytest.raises(ValueError) as info:
        load(path)
    assert str(info.value) == (
        f"{path}: Recording.t must be strictly increasing: row 4 (t = 0.2 s) is a duplicate of row 3 (t = 0.2 s)"
    )
    assert "np.float64" not in str(info.value)


def test_a_recording_with_a_source_names_it_in_every_later_error(tmp_path):
    path = tmp_path / "run.npz"
    save(make(6), path)
    rec = load(path)
    assert rec.source == str(path)
    assert rec.replace(meta={}).source == rec.slice(1, 4).source == str(path)
    with pytest.raises(ValueError, match=rf"^{path}: Recording\.geometry\['R'\] = 35\.0 m is implausibly large"):
        rec.replace(geometry={**rec.geometry, "R": 35.0})
    assert make(6).source is None  # built in memory: messages start with the field
    with pytest.raises(ValueError, match=r"^Recording\.geometry\['R'\]"):
        make(6, geometry={"R": 35.0})


def test_a_folder_is_not_a_recording(tmp_path):
    path = tmp_path / "d.npz"
    path.mkdir()
    with pytest.raises(IsADirectoryError, match=r"d\.npz: is a folder, not a recording file"):
        load(path)
    good = tmp_path / "run.csv"
    save(make(4), good)
    sidecar_path(good).unlink()
    sidecar_path(good).mkdir()
    with pytest.raises(IsADirectoryError, match=r"run\.json: is a folder, not the JSON sidecar of run\.csv"):
        load(good)


@pytest.mark.parametrize(
    "content, pattern",
    [
        ('{"R": 0.035, "R": 0.04}', r"run\.json: the key 'R' appears twice"),
        ('{"R": 1' + "0" * 400 + "}", r"run\.npz: Recording\.geometry\['R'\] = 10{400} m is too large for a float"),
        ('{"meta": {"truth": [1, 2]}}', r"Recording\.meta\['truth'\] must be an object of parameter name -> value"),
        ('{"meta": {"truth": {"m_p": "2 kg"}}}', r"Recording\.meta\['truth'\]\['m_p'\] must be a finite number"),
        ('{"meta": {"hold": "cubic"}}', r"Recording\.meta\['hold'\] must be 'zoh', 'linear' or null, got 'cubic'"),
        ('{"meta": {"noise": 0.1}}', r"Recording\.meta\['noise'\] must be an object"),
        ('{"meta": {"noise": {"encoder_counts": 40.5}}}', r"\['encoder_counts'\] must be a positive integer, got 40\.5"),
        ('{"meta": {"noise": {"pose_sd": [0.1, 0.1]}}}', r"\['pose_sd'\] must be one non-negative number or three"),
        ('{"meta": {"noise": {"torque_sd_total": -1}}}', r"\['torque_sd_total'\] must be a finite non-negative number"),
        ("[" * 100000 + "]" * 100000, r"run\.json: the JSON is nested too deeply"),
    ],
)
def test_sidecar_values_that_mecjax_reads_are_checked(tmp_path, content, pattern):
    path = tmp_path / "run.npz"
    save(make(4), path)
    sidecar_path(path).write_text(content)
    with pytest.raises(ValueError, match=pattern):
        load(path)


def test_meta_that_mecjax_writes_passes_its_own_checks():
    from mecjax.sensors import SensorNoise, apply_noise

    noisy = apply_noise(make(6), SensorNoise(torque_sd=0.01, encoder_counts=4096, pose_sd=(0.001, 0.001, 0.01)), 3)
    again = noisy.replace(meta=dict(noisy.meta, hold=None))  # validated again
    assert again.meta["noise"]["encoder_counts"] == 4096


def test_save_refuses_a_folder_and_leaves_nothing_behind(tmp_path):
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(IsADirectoryError, match=r"'.*d\.npz' is a folder: a recording cannot be written there"):
        save(make(4), tmp_path / "d.npz", overwrite=True)
    (tmp_path / "e.json").mkdir()  # the sidecar's name taken by a folder
    with pytest.raises(IsADirectoryError, match=r"e\.json' is a folder"):
        save(make(4), tmp_path / "e.csv", overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz", "e.json"]  # no sidecar, no temp file
