"""npz / csv loaders and load_demos: round trips through files in tmp_path, and bad input."""

import numpy as np
import pytest
import torch

from torch_demoopt.demos import Demonstrations, load_csv, load_demos, load_npz
from torch_demoopt.errors import UserInputError

T = 9


def _ref(x: np.ndarray, t: np.ndarray | None = None, points: int = T) -> torch.Tensor:
    """(points, D) np.interp of (L, D) data at equally spaced phases, independent of the lib."""
    s = np.linspace(0, 1, len(x)) if t is None else (t - t[0]) / (t[-1] - t[0])
    q = np.linspace(0, 1, points)
    return torch.from_numpy(np.stack([np.interp(q, s, x[:, d]) for d in range(x.shape[1])], 1))


def _raw(seed: int, lengths=(7, 12, 5), D=2):
    rng = np.random.default_rng(seed)
    xs = [rng.normal(size=(L, D)) for L in lengths]
    ts = [np.cumsum(rng.uniform(0.1, 1.0, size=L)) for L in lengths]
    return xs, ts


def _write_csv(path, header, rows, delim=","):
    lines = ([delim.join(header)] if header else []) + [delim.join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------------------ npz


def test_npz_one_array_per_demo_natural_order_with_times(tmp_path):
    xs, ts = _raw(0)
    p = tmp_path / "demos.npz"
    # demo_10 sorts after demo_2 in natural order
    np.savez(
        p,
        demo_10=xs[2],
        demo_2=xs[1],
        demo_1=xs[0],
        t_demo_2=ts[1],
        units=np.array("mm"),
        dof_names=np.array(["px", "py"]),
    )
    d = load_npz(p, T)
    assert isinstance(d, Demonstrations)
    assert d.names == ["demos.npz:demo_1", "demos.npz:demo_2", "demos.npz:demo_10"]
    assert (d.units, d.dof_names, d.source) == ("mm", ["px", "py"], str(p))
    assert d.positions.dtype == torch.float64 and d.positions.shape == (3, T, 2)
    torch.testing.assert_close(d.positions[0], _ref(xs[0]), rtol=0, atol=1e-12)
    torch.testing.assert_close(d.positions[1], _ref(xs[1], ts[1]), rtol=0, atol=1e-12)
    torch.testing.assert_close(d.positions[2], _ref(xs[2]), rtol=0, atol=1e-12)


def test_npz_units_argument_overrides_file_and_1d_arrays(tmp_path):
    p = tmp_path / "one_dof.npz"
    np.savez(p, a=np.arange(4.0), b=np.arange(6.0) * 2, units=np.array("mm"))
    d = load_npz(p, 3, units="m", dtype=torch.float32)
    assert (d.D, d.units, d.dof_names, d.positions.dtype) == (1, "m", ["x"], torch.float32)
    torch.testing.assert_close(
        d.positions[:, :, 0], torch.tensor([[0.0, 1.5, 3.0], [0.0, 5.0, 10.0]])
    )


@pytest.mark.parametrize("per_demo_times", [True, False])
def test_npz_positions_array_with_times(tmp_path, per_demo_times):
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(4, 10, 3))
    t = np.cumsum(rng.uniform(0.1, 1, size=(4, 10) if per_demo_times else (10,)), axis=-1)
    p = tmp_path / "block.npz"
    np.savez(p, positions=pos, times=t)
    d = load_npz(p, T)
    assert d.names == [f"block.npz:demo_{k}" for k in range(4)]
    assert d.dof_names == ["x", "y", "z"]
    for k in range(4):
        tk = t[k] if per_demo_times else t
        torch.testing.assert_close(d.positions[k], _ref(pos[k], tk), rtol=0, atol=1e-12)


def test_npz_positions_without_times_and_load_demos(tmp_path):
    pos = np.random.default_rng(2).normal(size=(3, 6, 2))
    p = tmp_path / "plain.npz"
    np.savez_compressed(p, positions=pos)
    d = load_demos(p, 6)
    torch.testing.assert_close(d.positions, torch.from_numpy(pos), rtol=0, atol=1e-12)


def _npz(tmp_path, name="bad.npz", **arrays):
    p = tmp_path / name
    np.savez(p, **arrays)
    return p


@pytest.mark.parametrize(
    "arrays, match",
    [
        ({"a": np.zeros((3, 2))}, r"bad.npz: found 1 demonstration"),
        ({"a": np.zeros((3, 2)), "b": np.zeros((3, 3))}, r"bad.npz:b: has D = 3"),
        ({"a": np.zeros((3, 2)), "b": np.zeros((1, 2))}, r"bad.npz:b: has 1 sample"),
        (
            {"a": np.zeros((3, 2)), "b": np.array([[0, 0], [0, 0], [np.inf, 0.0]])},
            r"bad.npz:b: value at row 2 \(0-based\), column 0 is inf",
        ),
        (
            {"a": np.zeros((3, 2)), "b": np.zeros((3, 2)), "t_b": np.array([0.0, 2.0, 1.0])},
            r"bad.npz:b: time stamps must be strictly increasing.*row 2",
        ),
        (
            {"a": np.zeros((3, 2)), "b": np.zeros((3, 2)), "t_b": np.array([0.0, 2.0])},
            r"bad.npz:b: has 3 samples but 2 time stamps",
        ),
        (
            {"a": np.zeros((3, 2)), "b": np.array([["1", "2"], ["3", "4"]])},
            r"bad.npz:b: values of type",
        ),
        (
            {"a": np.zeros((3, 2)), "b": np.zeros((3, 2)), "t_c": np.arange(3.0)},
            r"bad.npz.*\['t_c'\] have no matching demo",
        ),
        ({"a": np.zeros((3, 2, 2)), "b": np.zeros((3, 2))}, r"bad.npz:a: has shape \(3, 2, 2\)"),
        (
            {"positions": np.zeros((3, 4, 2)), "times": np.array([0.0, 1, 1, 2])},
            r"bad.npz:demo_0: time stamps must be strictly increasing",
        ),
        (
            {"positions": np.zeros((3, 4, 2)), "times": np.zeros((2, 4))},
            r"bad.npz:times has shape \(2, 4\)",
        ),
        ({"positions": np.zeros((3, 4))}, r"bad.npz:positions has shape \(3, 4\)"),
        ({"positions": np.zeros((1, 4, 2))}, r"bad.npz: found 1 demonstration"),
        ({"positions": np.zeros((3, 4, 2)), "extra": np.zeros(3)}, r"bad.npz.*\['extra'\]"),
        (
            {"a": np.zeros((3, 2)), "b": np.zeros((3, 2)), "dof_names": np.array(["x"])},
            r"bad.npz.*1 dof_names",
        ),
        ({"units": np.array("mm")}, r"bad.npz: found 0 demonstration"),
    ],
)
def test_npz_bad_content(tmp_path, arrays, match):
    p = _npz(tmp_path, **arrays)
    with pytest.raises(UserInputError, match=match):
        load_npz(p, T)


def test_npz_missing_empty_corrupt_and_pickled(tmp_path):
    with pytest.raises(UserInputError, match="nothere.npz: file not found"):
        load_npz(tmp_path / "nothere.npz", T)
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(UserInputError, match="empty.npz: file is empty"):
        load_npz(tmp_path / "empty.npz", T)
    (tmp_path / "junk.npz").write_bytes(b"this is not a zip archive")
    with pytest.raises(UserInputError, match="junk.npz: not an .npz archive"):
        load_npz(tmp_path / "junk.npz", T)
    (tmp_path / "trunc.npz").write_bytes(b"PK\x03\x04garbage")
    with pytest.raises(UserInputError, match="trunc.npz: cannot read"):
        load_npz(tmp_path / "trunc.npz", T)
    np.save(tmp_path / "single.npy", np.zeros((3, 4, 2)))
    (tmp_path / "single.npy").rename(tmp_path / "single.npz")
    with pytest.raises(UserInputError, match="single.npz: is a single .npy array"):
        load_npz(tmp_path / "single.npz", T)
    p = tmp_path / "objects.npz"
    np.savez(p, a=np.array([np.zeros(3), np.zeros(4)], dtype=object), b=np.zeros((3, 1)))
    with pytest.raises(UserInputError, match="objects.npz: cannot read"):
        load_npz(p, T)
    with pytest.raises(UserInputError, match="points"):
        load_npz(p, 1)


# ------------------------------------------------------------------------------ csv


def test_csv_one_file_per_demo_header_and_time(tmp_path):
    xs, ts = _raw(3)
    paths = []
    for k, (x, t) in enumerate(zip(xs, ts, strict=True)):
        rows = [[t[i], x[i, 0], x[i, 1]] for i in range(len(x))]
        paths.append(_write_csv(tmp_path / f"trial_{k + 1}.csv", ["time", "px", "py"], rows))
    d = load_csv(paths, T, units="mm")
    assert d.names == ["trial_1.csv", "trial_2.csv", "trial_3.csv"]
    assert (d.dof_names, d.units) == (["px", "py"], "mm")
    for k in range(3):
        torch.testing.assert_close(d.positions[k], _ref(xs[k], ts[k]), rtol=0, atol=1e-12)

    # the same files as a directory and as a glob, via load_demos too
    for src in (tmp_path, str(tmp_path / "trial_*.csv")):
        e = load_demos(src, T)
        assert e.names == d.names
        torch.testing.assert_close(e.positions, d.positions, rtol=0, atol=0)
    assert load_demos(paths, T).names == d.names


def test_csv_directory_natural_order(tmp_path):
    for k in (1, 2, 10):
        _write_csv(tmp_path / f"d{k}.csv", None, [[k, 0], [k, 1]])
    d = load_csv(tmp_path, 2)
    assert d.names == ["d1.csv", "d2.csv", "d10.csv"]
    torch.testing.assert_close(
        d.positions[:, 0, 0], torch.tensor([1.0, 2, 10], dtype=torch.float64)
    )


def test_csv_without_header_all_columns_are_dofs(tmp_path):
    xs, _ = _raw(4, D=3)
    paths = [_write_csv(tmp_path / f"{k}.csv", None, x.tolist()) for k, x in enumerate(xs)]
    d = load_csv(paths, T)
    assert d.dof_names == ["x", "y", "z"]
    for k in range(3):
        torch.testing.assert_close(d.positions[k], _ref(xs[k]), rtol=0, atol=1e-12)


def test_csv_id_column_single_file(tmp_path):
    xs, ts = _raw(5)
    rows = [
        [f"run{k}", t[i], x[i, 0], x[i, 1]]
        for k, (x, t) in enumerate(zip(xs, ts, strict=True))
        for i in range(len(x))
    ]
    p = _write_csv(tmp_path / "all.csv", ["demo", "t", "x", "y"], rows)
    d = load_csv(p, T)
    assert d.names == ["all.csv:demo=run0", "all.csv:demo=run1", "all.csv:demo=run2"]
    assert d.dof_names == ["x", "y"]
    for k in range(3):
        torch.testing.assert_close(d.positions[k], _ref(xs[k], ts[k]), rtol=0, atol=1e-12)
    # the header-less equivalent, columns given by index
    q = _write_csv(tmp_path / "noheader.csv", None, [[r[0][3:], *r[1:]] for r in rows])
    e = load_csv(q, T, id_column=0, time_column=1)
    assert e.names == ["noheader.csv:demo=0", "noheader.csv:demo=1", "noheader.csv:demo=2"]
    torch.testing.assert_close(e.positions, d.positions, rtol=0, atol=0)
    # text ids in a header-less file are not mistaken for a header
    r = _write_csv(tmp_path / "textids.csv", None, [r[:1] + r[2:] for r in rows])
    f = load_csv(r, T, id_column=0)
    assert f.names == ["textids.csv:demo=run0", "textids.csv:demo=run1", "textids.csv:demo=run2"]
    assert f.dof_names == ["x", "y"]
    torch.testing.assert_close(f.positions[1], _ref(xs[1]), rtol=0, atol=1e-12)


def test_csv_named_columns_delimiters_comments_text_and_trailing_separator(tmp_path):
    text = (
        "# exported by a mocap tool\n"
        "trial;stamp;label;q_a;q_b;\n"
        "1;0.0;start;0;10;\n"
        "\n"
        "1;1.0;mid;1;11;\n"
        "1;3.0;end;3;13;\n"
        "2;0.0;start;5;0;\n"
        "2;2.0;end;7;-2;\n"
    )
    p = tmp_path / "semi.csv"
    p.write_text(text)
    d = load_csv(p, 3, id_column="trial", time_column="stamp")
    assert d.names == ["semi.csv:trial=1", "semi.csv:trial=2"]
    assert d.dof_names == ["q_a", "q_b"]
    expected = torch.tensor(
        [[[0.0, 10], [1.5, 11.5], [3, 13]], [[5, 0], [6, -1], [7, -2]]], dtype=torch.float64
    )
    torch.testing.assert_close(d.positions, expected, rtol=0, atol=1e-12)

    w = tmp_path / "ws.csv"
    w.write_text("x y\n0 0\n1 2\n")
    v = tmp_path / "tab.csv"
    v.write_text("x\ty\n0\t0\n2\t4\n")
    e = load_csv([w, v], 3)
    torch.testing.assert_close(
        e.positions[:, 1], torch.tensor([[0.5, 1.0], [1.0, 2.0]], dtype=torch.float64)
    )


@pytest.mark.parametrize(
    "text, kw, match",
    [
        (
            "demo,t,x\n1,0,0\n1,1,abc\n2,0,0\n2,1,1\n",
            {},
            r"bad.csv:demo=1: line 3, column 'x': cannot parse 'abc'",
        ),
        (
            "Trial,t,x\n1,0,0\n1,1,1\n2,0,0\n2,1,\n",
            {"id_column": "Trial"},
            r"bad.csv:Trial=2: line 5, column 'x': cannot parse ''",
        ),
        ("\tx\ty\n\t0\t0\n\t1\t1\n", {}, r"bad.csv: found 1 demonstration"),
        (
            "demo,t,x\n1,0,0\n1,1,1\n2,0,nan\n2,1,1\n",
            {},
            r"bad.csv:demo=2: value at line 4, column 0 is nan",
        ),
        ("demo,t,x\n1,0,0\n1,1,1\n2,0,0\n2,1,inf\n", {}, r"bad.csv:demo=2: value at line 5"),
        (
            "demo,t,x\n1,0,0\n1,0,1\n2,0,0\n2,1,1\n",
            {},
            r"bad.csv:demo=1: time stamps must be strictly increasing, but line 3",
        ),
        ("demo,t,x\n1,0,0\n2,0,0\n2,1,1\n", {}, r"bad.csv:demo=1: has 1 sample"),
        ("t,x\n0,0\n1,1\n", {}, r"bad.csv: found 1 demonstration"),
        ("x,y\n0,0\n1\n", {}, r"bad.csv: line 3 has 1 fields but the header has 2"),
        ("x,y\n", {}, r"bad.csv: has a header line but no data"),
        ("# only a comment\n\n", {}, r"bad.csv: file is empty"),
        ("x,y\n0,0\n1,1\n", {"id_column": "trial"}, r"bad.csv: id_column 'trial' not found"),
        ("0,0\n1,1\n", {"time_column": "t"}, r"bad.csv: time_column 't' given by name"),
        ("0,0\n1,1\n", {"id_column": 5}, r"bad.csv: id_column index 5 out of range"),
        ("demo,t\n1,0\n1,1\n", {}, r"bad.csv: no numeric position columns"),
        ("0,1\n0,x\n", {}, r"bad.csv: line 2, column 1: cannot parse 'x'"),
    ],
)
def test_csv_bad_content(tmp_path, text, kw, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(UserInputError, match=match):
        load_csv(p, T, **kw)


def test_csv_bad_files(tmp_path):
    with pytest.raises(UserInputError, match="missing.csv: file not found"):
        load_csv(tmp_path / "missing.csv", T)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(UserInputError, match="empty.csv: file is empty"):
        load_csv([tmp_path / "empty.csv"], T)
    (tmp_path / "binary.csv").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(UserInputError, match="binary.csv: not a text file"):
        load_csv(tmp_path / "binary.csv", T)
    with pytest.raises(UserInputError, match=r"no files match"):
        load_csv(str(tmp_path / "nomatch_*.csv"), T)
    sub = tmp_path / "sub"
    sub.mkdir()
    with pytest.raises(UserInputError, match=r"sub: directory contains no \*.csv"):
        load_csv(sub, T)
    with pytest.raises(UserInputError, match="empty list"):
        load_csv([], T)


def test_csv_differing_dofs_between_files(tmp_path):
    a = _write_csv(tmp_path / "a.csv", None, [[0, 0], [1, 1]])
    b = _write_csv(tmp_path / "b.csv", None, [[0, 0, 0], [1, 1, 1]])
    with pytest.raises(UserInputError, match=r"b.csv: has D = 3 .* a.csv has D = 2"):
        load_csv([a, b], T)
    c = _write_csv(tmp_path / "c.csv", ["x", "y"], [[0, 0], [1, 1]])
    e = _write_csv(tmp_path / "e.csv", ["y", "x"], [[0, 0], [1, 1]])
    with pytest.raises(UserInputError, match=r"e.csv: position columns \['y', 'x'\] differ"):
        load_csv([c, e], T)


# ------------------------------------------------------------------------------ dispatch


def test_load_demos_unknown_suffix_and_missing(tmp_path):
    p = tmp_path / "demos.txt"
    p.write_text("0,0\n1,1\n")
    with pytest.raises(UserInputError, match=r"demos.txt: unsupported .*'.txt'.*\.npz.*\.csv"):
        load_demos(p, T)
    with pytest.raises(UserInputError, match=r"nowhere: no such file or directory"):
        load_demos(tmp_path / "nowhere", T)
    with pytest.raises(UserInputError, match=r"gone.npz: file not found"):
        load_demos(tmp_path / "gone.npz", T)
    with pytest.raises(UserInputError, match=r"gone.csv: file not found"):
        load_demos(str(tmp_path / "gone.csv"), T)
