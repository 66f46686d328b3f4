"""resample_to_phase: exact on linear data, ragged lengths, time stamps, errors."""

import numpy as np
import pytest
import torch

from torch_demoopt.demos import check_demo, resample_to_phase
from torch_demoopt.errors import UserInputError


def _linear(phase: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(L, D) positions a + b * phase."""
    return a[None, :] + phase[:, None] * b[None, :]


def test_exact_on_linear_data_ragged_by_index():
    a = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    b = torch.tensor([3.0, 0.25, -7.0], dtype=torch.float64)
    lengths = [2, 5, 17, 100]
    trajs = [
        _linear(torch.linspace(0, 1, L, dtype=torch.float64), a * k, b + k)
        for k, L in enumerate(lengths)
    ]
    out = resample_to_phase(trajs, 23)
    assert out.shape == (4, 23, 3)
    q = torch.linspace(0, 1, 23, dtype=torch.float64)
    expected = torch.stack([_linear(q, a * k, b + k) for k in range(len(lengths))])
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-12)


def test_exact_on_linear_in_time_data_with_nonuniform_times():
    g = torch.Generator().manual_seed(3)
    trajs, times, expected = [], [], []
    q = torch.linspace(0, 1, 31, dtype=torch.float64)
    for k, L in enumerate([7, 40, 13]):
        t = torch.cumsum(torch.rand(L, generator=g, dtype=torch.float64) + 0.05, 0) + 10.0 * k
        phase = (t - t[0]) / (t[-1] - t[0])
        a = torch.tensor([k, 1.0], dtype=torch.float64)
        b = torch.tensor([2.0, -k], dtype=torch.float64)
        trajs.append(_linear(phase, a, b))
        times.append(t)
        expected.append(_linear(q, a, b))
    out = resample_to_phase(trajs, 31, times)
    torch.testing.assert_close(out, torch.stack(expected), rtol=0, atol=1e-12)


def test_matches_numpy_interp_on_random_data():
    g = torch.Generator().manual_seed(0)
    trajs, times = [], []
    for L in [9, 25, 4]:
        trajs.append(torch.randn(L, 2, generator=g, dtype=torch.float64))
        times.append(torch.cumsum(torch.rand(L, generator=g, dtype=torch.float64) + 0.01, 0))
    T = 50
    q = np.linspace(0, 1, T)
    for use_times in (False, True):
        out = resample_to_phase(trajs, T, times if use_times else None)
        for k, x in enumerate(trajs):
            if use_times:
                t = times[k].numpy()
                s = (t - t[0]) / (t[-1] - t[0])
            else:
                s = np.linspace(0, 1, x.shape[0])
            ref = np.stack([np.interp(q, s, x[:, d].numpy()) for d in range(2)], axis=1)
            torch.testing.assert_close(out[k], torch.from_numpy(ref), rtol=0, atol=1e-12)


def test_endpoints_kept_exactly_and_batched_equals_loop():
    g = torch.Generator().manual_seed(1)
    trajs = [torch.randn(L, 3, generator=g, dtype=torch.float64) for L in (6, 11, 30)]
    out = resample_to_phase(trajs, 8)
    for k, x in enumerate(trajs):
        assert torch.equal(out[k, 0], x[0])
        assert torch.equal(out[k, -1], x[-1])
        torch.testing.assert_close(out[k], resample_to_phase([x], 8)[0], rtol=0, atol=0)


def test_same_length_same_points_is_identity():
    g = torch.Generator().manual_seed(2)
    x = torch.randn(3, 20, 2, generator=g, dtype=torch.float64)
    torch.testing.assert_close(resample_to_phase(list(x), 20), x, rtol=0, atol=1e-14)


def test_dtype_preserved_and_absolute_clock_times_in_float32():
    # Unix-like time stamps: a phase computed in float32 would collapse to a few values.
    t = torch.tensor([1.7e9, 1.7e9 + 0.5, 1.7e9 + 1.0], dtype=torch.float64)
    x = torch.tensor([[0.0], [1.0], [4.0]], dtype=torch.float32)
    out = resample_to_phase([x, x], 5, [t, t])
    assert out.dtype == torch.float32
    expected = torch.tensor([0.0, 0.5, 1.0, 2.5, 4.0], dtype=torch.float32)
    torch.testing.assert_close(out[0, :, 0], expected, rtol=0, atol=1e-6)


def test_one_dimensional_input_is_one_dof():
    out = resample_to_phase([torch.tensor([0.0, 2.0]), torch.tensor([1.0, 1.0, 1.0])], 3)
    assert out.shape == (2, 3, 1)
    torch.testing.assert_close(out[0, :, 0], torch.tensor([0.0, 1.0, 2.0]), rtol=0, atol=0)


def test_integer_input_becomes_float64():
    out = resample_to_phase([torch.tensor([[0], [2]]), torch.tensor([[0], [4]])], 3)
    assert out.dtype == torch.float64
    torch.testing.assert_close(out[1, 1, 0], torch.tensor(2.0, dtype=torch.float64))


def test_mixed_none_times_entries():
    x = torch.tensor([[0.0], [1.0], [3.0]], dtype=torch.float64)
    t = torch.tensor([0.0, 2.0, 3.0], dtype=torch.float64)
    out = resample_to_phase([x, x], 4, [None, t])
    # by index: phases 0, .5, 1 -> at 1/3: 2/3 ; by time: phases 0, 2/3, 1 -> at 1/3: 0.5
    torch.testing.assert_close(out[0, 1, 0], torch.tensor(2 / 3, dtype=torch.float64))
    torch.testing.assert_close(out[1, 1, 0], torch.tensor(0.5, dtype=torch.float64))


@pytest.mark.parametrize(
    "trajs, times, points, match",
    [
        ([torch.zeros(1, 2), torch.zeros(3, 2)], None, 5, "demo 0: .*1 sample"),
        ([torch.zeros(3, 2), torch.zeros(3, 3)], None, 5, "demo 1: .*D = 3"),
        (
            [torch.zeros(3, 2), torch.zeros(3, 2)],
            [None, torch.tensor([0.0, 1.0, 1.0])],
            5,
            "demo 1: .*strictly increasing.*row 2",
        ),
        (
            [torch.zeros(3, 2), torch.zeros(3, 2)],
            [None, torch.tensor([0.0, 1.0])],
            5,
            "demo 1: .*2 time stamps",
        ),
        (
            [torch.zeros(3, 2), torch.tensor([[0.0, 0], [float("nan"), 0], [0, 0]])],
            None,
            5,
            "demo 1: .*row 1",
        ),
        ([torch.zeros(3, 2)], [torch.tensor([0.0, float("inf"), 2.0])], 5, "time at row 1"),
        ([torch.zeros(3, 2)], None, 1, "points"),
        ([torch.zeros(3, 2)], None, 2.5, "points"),
        ([], None, 5, "no trajectories"),
        ([torch.zeros(3, 2, 1)], None, 5, r"shape \(L, D\)"),
    ],
)
def test_bad_input_raises(trajs, times, points, match):
    with pytest.raises(UserInputError, match=match):
        resample_to_phase(trajs, points, times)


def test_names_appear_in_errors():
    with pytest.raises(UserInputError, match="walk.csv"):
        resample_to_phase([torch.zeros(3, 1), torch.zeros(1, 1)], 4, names=["a.csv", "walk.csv"])


def test_check_demo_row_labels():
    x = torch.zeros(4, 1)
    x[2, 0] = float("inf")
    with pytest.raises(UserInputError, match="f.csv: value at line 9, column 0 is inf"):
        check_demo(x, None, "f.csv", row=lambda r: f"line {r + 7}")
