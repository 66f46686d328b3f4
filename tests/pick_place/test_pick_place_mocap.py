"""Motion-capture loader (demos/mocap.py): good files give the same demos as resampling the
recordings directly; bad files raise UserInputError naming the file and line."""

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.demos import resample_to_phase
from torch_demoopt.demos.mocap import load_mocap
from torch_demoopt.demos.pick_place import pick_place_recordings
from torch_demoopt.errors import UserInputError

F64 = torch.float64


def write_takes(
    tmp_path, header="time,wrist_x,wrist_y,wrist_z", sep=",", scale=1.0, frames=False, per_box=1
):
    x, t, names = pick_place_recordings(torch.Generator().manual_seed(0), per_box=per_box)
    paths = []
    for xk, tk, name in zip(x, t, names, strict=True):
        lines = [header] if header else []
        for i, (p, ti) in enumerate(zip(xk.tolist(), tk.tolist(), strict=True)):
            first = str(i) if frames else repr(ti)
            lines.append(sep.join([first, *(repr(v * scale) for v in p)]))
        path = tmp_path / f"{name}.csv"
        path.write_text("\n".join(lines) + "\n")
        paths.append(path)
    return paths, x, t


def test_marker_columns_and_time_give_the_resampled_recordings(tmp_path):
    paths, x, t = write_takes(tmp_path)
    d = load_mocap(tmp_path, 15, marker="wrist")
    assert d.positions.shape == (3, 15, 3) and d.units == "m" and d.dof_names == ["x", "y", "z"]
    assert d.names == [p.name for p in paths]
    assert_close(d.positions, resample_to_phase(x, 15, t), rtol=0, atol=1e-12)


def test_plain_xyz_semicolons_mm_scale_and_extra_columns(tmp_path):
    paths, x, t = write_takes(tmp_path, header="Time (Seconds);X;Y;Z", sep=";", scale=1000.0)
    text = paths[0].read_text().splitlines()
    # an extra label column and a comment line are ignored
    paths[0].write_text(
        "\n".join(["# exported take", text[0] + ";label"] + [ln + ";ok" for ln in text[1:]]) + "\n"
    )
    d = load_mocap([str(p) for p in paths], 15, scale=0.001)
    assert_close(d.positions, resample_to_phase(x, 15, t), rtol=0, atol=1e-9)


def test_frame_column_is_timed_by_the_rate(tmp_path):
    _, x, t = write_takes(tmp_path, header="frame,x,y,z", frames=True)
    d = load_mocap(str(tmp_path / "*.csv"), 11, rate=120.0)
    assert_close(d.positions, resample_to_phase(x, 11, t), rtol=0, atol=1e-12)


def test_headerless_four_columns_are_t_x_y_z(tmp_path):
    _, x, t = write_takes(tmp_path, header=None, sep=" ")
    d = load_mocap(tmp_path, 15)
    assert_close(d.positions, resample_to_phase(x, 15, t), rtol=0, atol=1e-12)


def test_demo_id_column_splits_one_file(tmp_path):
    path = tmp_path / "all.csv"
    path.write_text(
        "demo,t,x,y,z\n"
        + "\n".join(f"{k},{i * 0.1},{k + i},{2 * i},{0.5}" for k in (1, 2) for i in range(4))
        + "\n"
    )
    d = load_mocap(path, 4)
    assert d.names == ["all.csv:demo=1", "all.csv:demo=2"]
    assert_close(d.positions[1, :, 0], torch.tensor([2.0, 3.0, 4.0, 5.0], dtype=F64))


def test_gaps_fail_or_are_interpolated_in_time(tmp_path):
    path = tmp_path / "take.csv"
    rows = ["t,x,y,z", "0.0,0,0,0", "0.1,1,1,1", "0.3,,3,3", "0.4,4,4,4"]
    path.write_text("\n".join(rows) + "\n")
    other = tmp_path / "other.csv"
    other.write_text("t,x,y,z\n0,0,0,0\n1,1,1,1\n")
    with pytest.raises(UserInputError, match=r"take.csv: line 4, axis x: missing sample"):
        load_mocap([path, other], 5)
    d = load_mocap([path, other], 5, fill_gaps=True)
    # x at t = 0.3 interpolated between (0.1, 1) and (0.4, 4) -> 3; phases 0, .25, .5, .75, 1
    assert_close(d.positions[0, :, 0], torch.tensor([0.0, 1.0, 2.0, 3.0, 4.0], dtype=F64))
    rows[1] = "0.0,,0,0"  # a gap at the start cannot be filled
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(UserInputError, match="start or end"):
        load_mocap([path, other], 5, fill_gaps=True)


@pytest.mark.parametrize(
    "content, kwargs, match",
    [
        ("", {}, "empty"),
        ("t,x,y,z\n", {}, "no data lines"),
        ("t,a,b,c\n0,1,2,3\n1,2,3,4\n", {}, "no columns x, y, z"),
        ("t,x,y,z\n0,1,2,3\n1,2,3,4\n", {"marker": "wrist"}, "marker 'wrist' axis x"),
        ("x,y,z\n1,2,3\n2,3,4\n", {}, "no time column"),
        ("frame,x,y,z\n0,1,2,3\n1,2,3,4\n", {"rate": None}, "capture rate"),
        ("t,x,y,z\n0,1,2,3\n1,2,abc,4\n", {}, r"line 3, column 'y': cannot parse 'abc'"),
        ("t,x,y,z\n0,1,2,3\n0,2,3,4\n", {}, "strictly increasing"),
        ("t,x,y,z\n0,1,2,3\n1,2,3\n", {}, "line 3 has 3 fields"),
        ("t,x,y,z\n0,1,2,inf\n1,2,3,4\n", {}, "must be finite"),
        ("t,x,y,z\n0,1,2,3\n", {}, "at least 2 samples|needs at least 2"),
        ("0 1 2\n1 2 3\n", {}, "exactly 4 columns"),
    ],
)
def test_bad_files_raise(tmp_path, content, kwargs, match):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    good = tmp_path / "good.csv"
    good.write_text("t,x,y,z\n0,0,0,0\n1,1,1,1\n")
    with pytest.raises(UserInputError, match=match):
        load_mocap([path, good], 5, **kwargs)


def test_missing_file_single_take_and_bad_scale(tmp_path):
    with pytest.raises(UserInputError, match="not found"):
        load_mocap(tmp_path / "nope.csv", 5)
    one = tmp_path / "one.csv"
    one.write_text("t,x,y,z\n0,0,0,0\n1,1,1,1\n")
    with pytest.raises(UserInputError, match="at least 2 are needed"):
        load_mocap(one, 5)
    with pytest.raises(UserInputError, match="scale"):
        load_mocap(one, 5, scale=0.0)
