"""A goal switch from the command line (``promp.blend``): the blend's metrics, figure and
ProMP in the run folder, and the refusals, through the entry point's job in process."""

import json
import re

import pytest
import torch
from cli_helpers import run_job

from torch_demoopt.metrics import CONDITIONED_KEYS
from torch_demoopt.promp import ProMP

TINY = [
    "task=pick_place",
    "optimizer.iterations=3",
    "optimizer.samples=40",
    "scene.grid_resolution=32",
    "logger.progress=false",
    "promp.samples=100",
]


@pytest.fixture(scope="module")
def blend_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("blend") / "run"
    proc = run_job([*TINY, "promp.blend={from: 2, to: 4, at: 0.5}", f"hydra.run.dir={run_dir}"])
    assert proc.returncode == 0, proc.stderr
    return run_dir, proc.stdout


def test_the_blend_has_its_metrics_units_and_log_line(blend_run):
    run_dir, log = blend_run
    m = json.loads((run_dir / "metrics.json").read_text())
    blend = m["blend"]
    assert {k: blend[k] for k in ("from", "to", "at", "width")} == {
        "from": 2,
        "to": 4,
        "at": 0.5,
        "width": 0.2,
    }
    assert set(CONDITIONED_KEYS) | {"max_step_ratio"} <= set(blend)
    assert blend["goal_error"] < 0.01  # the blend ends at box 4
    assert 0.0 < blend["max_step_ratio"] < 1.5  # no jump where it switches
    # both boxes are conditioned on, box 2 added to condition_on's [4]
    assert set(m["conditioned"]) == {"box_2", "box_4"}
    assert m["units"]["blend"]["goal_error"] == "m"
    assert m["units"]["blend"]["max_step_ratio"] == "ratio"
    assert "blend box 2 -> box 4 at phase 0.5" in log


def test_the_blend_is_saved_and_drawn(blend_run):
    run_dir, _ = blend_run
    raw = torch.load(run_dir / "result.pt", weights_only=True)
    p = ProMP.from_state_dict(raw["extra"]["promp"]["blended"]["box_2_to_box_4"])
    end = p.marginals(torch.tensor([1.0], dtype=torch.float64))[0][0]
    torch.testing.assert_close(end, raw["extra"]["promp"]["goals"]["box_4"], rtol=0, atol=0.01)
    assert (run_dir / "blend.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("promp.blend={from: 2}", "promp.blend.to=None must be a box number"),
        ("promp.blend={from: 2, to: 9}", "promp.blend.to=9: box 9 does not exist"),
        ("promp.blend={from: 2, to: 4, at: 1.5}", "would not start or not finish"),
        ("promp.blend={from: 4, to: 2, at: 0.9, width: 2}", "from phase -0.1 to 1.9"),
        ("promp.blend={}", "promp.blend.from=None must be a box number"),
        (["promp.blend={from: 2, to: 4, at: 0.5}", "promp.phase=0.4"], "promp.phase=0.4"),
        ("promp.blend={from: 2, to: 4, speed: 1}", "unknown key\\(s\\) \\['speed'\\]"),
        ("promp.blend={from: 4, to: 4}", "to itself"),
    ],
)
def test_bad_blends_fail_before_the_run_with_one_line(tmp_path, override, message):
    overrides = override if isinstance(override, list) else [override]
    proc = run_job([*TINY, *overrides], cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert re.search(message, proc.stderr), proc.stderr
    assert proc.stderr.count("\n") == 1
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_a_blend_without_goals_is_refused(tmp_path):
    proc = run_job(
        ["task=letter", "optimizer.iterations=2", "promp.blend={from: 1, to: 2}"], cwd=tmp_path
    )
    assert proc.returncode == 2
    assert "this task has no goals" in proc.stderr


def test_the_stage_promps_run_for_promp_duration():
    """promp.duration is the ProMPs' time base, kept through conditioning and the blend."""
    import torch_demoopt as tdo
    from torch_demoopt.errors import UserInputError

    overrides = [*TINY, "promp.blend={from: 2, to: 4}", "logger.figures=false"]
    st = tdo.run(tdo.compose(*overrides, "promp.duration=1.7")).stage
    assert {p.duration for p in (st.optimised, st.demos, *st.conditioned.values())} == {1.7}
    assert next(iter(st.blended.values())).duration == 1.7
    with pytest.raises(UserInputError, match="promp.duration=0"):
        tdo.run(tdo.compose(*overrides, "promp.duration=0"))
