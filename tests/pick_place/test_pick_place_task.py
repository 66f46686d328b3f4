"""The pick_place task: config presets, the problem it builds, the scenes A-D as documented,
scenes from files, and clear errors."""

from pathlib import Path

import pytest
import torch
from torch.testing import assert_close

from torch_demoopt.config import register_configs
from torch_demoopt.errors import UserInputError
from torch_demoopt.scene import Scene
from torch_demoopt.scene.depth_camera import PinholeCamera, synthetic_scan
from torch_demoopt.scene.point_cloud import save_point_cloud
from torch_demoopt.scene.primitives import primitive_from_dict
from torch_demoopt.tasks import build_problem

CONF = str(Path(__file__).resolve().parents[2] / "conf")
F64 = torch.float64
SMALL = ["scene.grid_resolution=24"]


def compose(overrides, to_object=True):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    register_configs()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = hydra_compose("config", overrides=overrides)
    return OmegaConf.to_object(cfg) if to_object else cfg


def test_default_job_is_pick_place_setting_d_box_4_window_3_of_15():
    cfg = compose([])
    assert cfg.task.name == "pick_place" and cfg.task.points == 15
    assert cfg.window.size == "3/15" and cfg.promp.condition_on == [4]
    assert cfg.scene.source == "primitives" and len(cfg.scene.obstacles) == 5
    assert cfg.task.demo_boxes == [1, 3, 5] and cfg.task.demos_per_box == 3
    # the letter task brings its own scene and window; the command line still wins
    letter = compose(["task=letter"])
    assert letter.scene.obstacles[0]["kind"] == "circle" and letter.window.size == "11"
    assert compose(["task=letter", "window.size=5"]).window.size == "5"
    assert compose(["scene=pick_place_b"]).window.size == "3/15"


def test_problem_shapes_goals_and_reward():
    cfg = compose(SMALL)
    p = build_problem(cfg)
    assert p.demos.positions.shape == (9, 15, 3) and p.demos.units == "m"
    assert p.demo_dist.mean.shape == (15, 3) and p.demo_dist.covariance.shape == (45, 45)
    assert_close(p.goals, torch.tensor(cfg.task.boxes, dtype=F64))
    assert p.goal_names == ["box_1", "box_2", "box_3", "box_4", "box_5"]
    assert p.sdf.resolution == (24, 24, 24) and p.sdf.dim == 3
    assert_close(p.sdf.lower, torch.tensor(cfg.scene.grid_lower, dtype=F64))
    assert build_problem(cfg).sdf is p.sdf  # the same scene is built once per process
    r = p.reward_fn(p.demos.positions)
    assert r.shape == (9, 15) and (r <= 0).all()
    # the grid field agrees with the exact one at the demos (trilinear error of a coarse grid)
    exact = p.scene.analytic_sdf(p.demos.positions)
    h = float(p.sdf.spacing.norm())
    assert float((p.sdf(p.demos.positions) - exact).abs().max()) < h


def min_clearance(setting):
    cfg = compose([f"scene=pick_place_{setting}"])
    scene = Scene.from_config(cfg.scene.obstacles, 3, cfg.scene.safety_radius)
    demos = build_problem(compose([f"scene=pick_place_{setting}", *SMALL])).demos
    return scene.analytic_sdf(demos.positions).amin(1), demos.names, cfg.scene.safety_radius


def test_scenes_a_to_d_meet_the_demonstrations_as_documented():
    d, names, eps = min_clearance("a")  # only the table, far below the demos
    assert (d > eps).all()
    d, _, _ = min_clearance("b")  # the wall: every demo within eps, 8 of 9 through it
    assert (d < eps).all() and int((d < 0).sum()) >= 8
    d, names, _ = min_clearance("c")  # only the demos to box 5
    to5 = torch.tensor([n.startswith("box5") for n in names])
    assert (d[to5] < eps).all() and (d[~to5] > 0.09).all()  # "the others stay > 9 cm away"
    d, _, _ = min_clearance("d")  # the turned box: every demo within eps
    assert (d < eps).all() and (d < 0).any()


def test_scene_from_a_synthetic_point_cloud_matches_the_primitives(tmp_path):
    prims = [
        primitive_from_dict(o, 3, i)
        for i, o in enumerate(compose(["scene=pick_place_c"]).scene.obstacles)
    ]
    cam = PinholeCamera(width=240, height=180)
    path = save_point_cloud(
        tmp_path / "scan_c.npy", synthetic_scan(prims, cam, torch.Generator().manual_seed(0))
    )
    cfg = compose(["scene=from_point_cloud", f"scene.path={path}", "scene.grid_resolution=48"])
    p = build_problem(cfg)
    assert p.scene.is_empty
    exact = Scene(prims, 3, 0.03).analytic_sdf(p.demos.positions)
    err = (p.sdf(p.demos.positions) - exact).abs().max()
    assert float(err) < 1.5 * float(p.sdf.spacing.norm())  # within the grid's resolution


def test_demos_from_a_mocap_file(tmp_path):
    from torch_demoopt.demos.pick_place import pick_place_recordings

    x, t, names = pick_place_recordings(torch.Generator().manual_seed(3), per_box=1)
    for xk, tk, n in zip(x, t, names, strict=True):
        rows = ["time,wrist_x,wrist_y,wrist_z"] + [
            ",".join(map(repr, [ti, *(1000 * v for v in p)]))
            for ti, p in zip(tk.tolist(), xk.tolist(), strict=True)
        ]
        (tmp_path / f"{n}.csv").write_text("\n".join(rows) + "\n")
    cfg = compose([f"task.demos={tmp_path}", "task.marker=wrist", "task.scale=0.001", *SMALL])
    p = build_problem(cfg)
    assert p.demos.positions.shape == (3, 15, 3)
    assert_close(p.demos.positions[:, -1], torch.stack([xk[-1] for xk in x]), rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["scene=from_point_cloud"], "scene.path"),
        (["scene=from_mesh"], "scene.path"),
        (["scene=from_point_cloud", "scene.path=/nonexistent/scan.ply"], "not found"),
        (["scene.source=point_cloud", "scene.path=x.ply"], "scene.obstacles must be empty"),
        (["scene.path=x.ply"], "scene.source=primitives"),
        (["scene.source=lidar"], "scene.source='lidar'"),
        (["scene.grid_upper=null"], "both scene.grid_lower and scene.grid_upper"),
        (["scene.grid_lower=[0.0, 0.0, 1.0]"], "must be below"),
        (["scene.grid_padding=-1"], "grid_padding"),
        (["task.boxes=[[0.0, 0.5]]"], r"task.boxes\[0\]"),
        (["task.demo_boxes=[6]"], "between 1 and 5"),
        (["task.demos=/nonexistent.npz"], "nonexistent"),
        (["scene=from_point_cloud", "scene.path=x.ply", "scene.fill=magic"], "scene.fill"),
    ],
)
def test_bad_settings_fail_clearly(tmp_path, overrides, match):
    if any("x.ply" in o for o in overrides):
        save_point_cloud(tmp_path / "x.ply", torch.tensor([[0.0, 0.0, 0.0]], dtype=F64))
        overrides = [o.replace("x.ply", str(tmp_path / "x.ply")) for o in overrides]
    with pytest.raises(UserInputError, match=match):
        build_problem(compose([*overrides, *SMALL]))


def test_auto_grid_bounds_cover_demos_and_obstacles():
    cfg = compose(
        ["scene.grid_lower=null", "scene.grid_upper=null", "scene.grid_padding=0.01", *SMALL]
    )
    p = build_problem(cfg)
    lo, hi = p.scene.bounds_around(p.demos.positions, 0.0)
    assert (p.sdf.lower <= lo - 0.01 + 1e-12).all() and (p.sdf.upper >= hi + 0.01 - 1e-12).all()


def test_the_arm_keeps_its_own_safety_radius():
    """robot.safety_radius (the spheres' clearance) overrides the scene's; null falls back."""
    from torch_demoopt.tasks.robot_setup import arm_safety_radius

    kuka = compose(["robot=kuka_iiwa14"])
    assert kuka.scene.safety_radius == 0.05 and arm_safety_radius(kuka) == 0.03
    assert arm_safety_radius(compose(["robot=kuka_iiwa14", "robot.safety_radius=null"])) == 0.05
    for bad in ("-0.01", "0"):
        with pytest.raises(UserInputError, match="robot.safety_radius"):
            arm_safety_radius(compose(["robot=kuka_iiwa14", f"robot.safety_radius={bad}"]))


def test_consensus_auto_is_global_in_joint_space_and_average_in_task_space():
    from torch_demoopt.config.schema import check_choices
    from torch_demoopt.optim.optimize import validate

    for overrides, expected in (
        ([], "average"),
        (["robot=kuka_iiwa14"], "average"),  # task space + IK
        (["robot=kuka_iiwa14", "space=joint"], "global"),
        (["task=letter", "robot=planar_2link", "space=joint"], "global"),
        (["robot=kuka_iiwa14", "space=joint", "window.consensus=average"], "average"),
    ):
        cfg = compose(overrides)
        assert cfg.window.consensus in ("auto", "average")
        check_choices(cfg)
        assert cfg.window.consensus == expected, overrides
    unresolved = compose([])
    with pytest.raises(UserInputError, match="auto is resolved"):
        validate(unresolved.optimizer, unresolved.window, unresolved.merge, 15, 3)


def test_grid_resolution_zero_is_an_error_not_the_default():
    with pytest.raises(UserInputError, match="resolution"):
        build_problem(compose([*SMALL, "scene.grid_resolution=0"]))
