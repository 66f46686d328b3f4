"""result.pt round trip, safe loading, format checks and atomic writes."""

import json

import pytest
import torch
from omegaconf import OmegaConf
from torch.testing import assert_close

from torch_demoopt.distributions.gaussian import TrajectoryGaussian
from torch_demoopt.errors import UserInputError
from torch_demoopt.io import FORMAT, VERSION, atomic_path, load_result, save_result, write_json
from torch_demoopt.optim.merge import MergeInfo
from torch_demoopt.optim.optimize import OptimizationResult

T, D, W, S = 6, 2, 3, 4


def random_gaussian(g, batch=(), t=T):
    m = t * D
    a = torch.randn(*batch, m, m, generator=g, dtype=torch.float64)
    cov = a @ a.mT / m + 0.1 * torch.eye(m, dtype=torch.float64)
    return TrajectoryGaussian(torch.randn(*batch, t, D, generator=g, dtype=torch.float64), cov)


def make_result():
    g = torch.Generator().manual_seed(0)
    return OptimizationResult(
        final=random_gaussian(g),
        demos=random_gaussian(g),
        initial=random_gaussian(g),
        windows=random_gaussian(g, (W,), S),
        window_starts=torch.tensor([0, 1, 2]),
        history={"reward/mean": torch.tensor([-3.0, -1.0]), "kl/demos": torch.tensor([2.0, 1.5])},
        status="converged",
        iterations=2,
        seconds=0.5,
        merge=MergeInfo("chain", repaired=True, kept_fraction=0.75),
        eta=torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64),
    )


def test_round_trip(tmp_path):
    res = make_result()
    config = OmegaConf.create({"optimizer": {"B": 1.0}, "window": {"size": "3/15"}, "seed": 4})
    metrics = {"kl_to_demos": 1.5, "variance_ratio_far": None, "warnings": []}
    extra = {"demonstrations": {"positions": torch.ones(2, T, D), "names": ("a", "b")}}
    path = save_result(tmp_path / "result.pt", res, config, metrics, extra)

    raw = torch.load(path, weights_only=True)  # plain containers and tensors only
    assert raw["format"] == FORMAT and raw["version"] == VERSION

    out = load_result(path)
    for name in ("final", "demos", "initial", "windows"):
        a, b = getattr(out, name), getattr(res, name)
        assert_close(a.mean, b.mean, rtol=0, atol=0)
        assert_close(a.covariance, b.covariance, rtol=0, atol=0)
    assert out.windows.mean.shape == (W, S, D)
    assert out.final.mean.shape == (T, D) and out.final.covariance.shape == (T * D, T * D)
    # same parameters -> the same samples from the same seed
    x = out.final.sample(5, torch.Generator().manual_seed(9))
    assert x.shape == (5, T, D)
    assert_close(x, res.final.sample(5, torch.Generator().manual_seed(9)), rtol=0, atol=1e-12)
    assert_close(out.history["kl/demos"], res.history["kl/demos"], rtol=0, atol=0)
    assert out.window_starts.tolist() == [0, 1, 2]
    assert out.status == "converged" and out.converged and out.iterations == 2
    assert out.seconds == 0.5
    assert out.merge == {"kind": "chain", "repaired": True, "kept_fraction": 0.75}
    assert_close(out.eta, res.eta, rtol=0, atol=0)
    assert out.config == {"optimizer": {"B": 1.0}, "window": {"size": "3/15"}, "seed": 4}
    assert out.metrics == metrics
    assert out.extra["demonstrations"]["names"] == ["a", "b"]
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left


@pytest.mark.parametrize(
    "payload, match",
    [
        ({"format": FORMAT, "version": VERSION + 1}, "version"),
        ({"format": "something.else", "version": VERSION}, "not a torch_demoopt result"),
        ([1, 2, 3], "not a torch_demoopt result"),
        ({"format": FORMAT, "version": VERSION, "final": {}}, "incomplete"),
        ({"format": "torch_demoopt.stomp_result", "version": 1}, "load_stomp_result"),
    ],
)
def test_foreign_or_unknown_files_fail(tmp_path, payload, match):
    path = tmp_path / "result.pt"
    torch.save(payload, path)
    with pytest.raises(UserInputError, match=match):
        load_result(path)


def test_missing_and_garbage_files_fail(tmp_path):
    with pytest.raises(UserInputError, match="no such result file"):
        load_result(tmp_path / "nope.pt")
    run = tmp_path / "run"
    run.mkdir()
    (run / "result.pt").write_bytes(b"")
    with pytest.raises(UserInputError, match=r"is a run folder; give its result file"):
        load_result(run)
    (tmp_path / "junk.pt").write_text("not a torch file")
    with pytest.raises(UserInputError, match="cannot be read"):
        load_result(tmp_path / "junk.pt")
    (tmp_path / "metrics.json").write_text('{"collision_free_rate": 1.0}' * 50)
    with pytest.raises(UserInputError, match="give the result.pt of a run") as info:
        load_result(tmp_path / "metrics.json")
    assert len(str(info.value)) < 400  # torch's own message can run to pages


def test_unstorable_extra_writes_nothing(tmp_path):
    with pytest.raises(TypeError, match=r"extra\['bad'\]"):
        save_result(tmp_path / "result.pt", make_result(), {}, {}, {"bad": object()})
    assert list(tmp_path.iterdir()) == []


def test_atomic_path_keeps_the_old_file_on_failure(tmp_path):
    target = tmp_path / "metrics.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash while writing")
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]


def test_write_json_refuses_nan(tmp_path):
    with pytest.raises(ValueError):
        write_json(tmp_path / "m.json", {"x": float("nan")})
    assert list(tmp_path.iterdir()) == []
    write_json(tmp_path / "m.json", {"x": 1.0, "y": None})
    assert json.loads((tmp_path / "m.json").read_text()) == {"x": 1.0, "y": None}
