"""RobotSpheres: the shipped iiwa spheres, spheres moving rigidly with their links (against
an independent Rodrigues rotation), the planar closed form, fit_spheres' spacing rule,
YAML round trips, self-collision pairs, the fit tool, and UserInputErrors for bad files."""

import importlib.util
import math
from pathlib import Path

import pytest
import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.robots import (
    IIWA14_SPHERES,
    IIWA14_URDF,
    KinematicChain,
    Planar2Link,
    RobotSpheres,
    fit_spheres,
    load_sphere_spec,
    save_sphere_spec,
)

F64 = torch.float64
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def iiwa():
    return KinematicChain.from_urdf(IIWA14_URDF, "iiwa_link_ee")


@pytest.fixture(scope="module")
def spheres(iiwa):
    return RobotSpheres(iiwa, IIWA14_SPHERES)


def rodrigues(axis, angle):
    axis = axis / axis.norm()
    k = torch.tensor(
        [[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]], dtype=F64
    )
    return torch.eye(3, dtype=F64) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def test_shipped_iiwa_spheres(spheres, iiwa):
    assert len(spheres) == 20
    covered = set(spheres.sphere_links)
    assert covered == {f"iiwa_link_{i}" for i in range(1, 8)} | {"iiwa_link_ee"}
    assert float(spheres.radii.min()) >= 0.05 and float(spheres.radii.max()) <= 0.08
    # at q = 0 every frame is parallel to the base and stacked on z (see the URDF README)
    c = spheres.centers(torch.zeros(7, dtype=F64))
    assert c.shape == (20, 3)
    heights = torch.tensor([0.0, 0.1575, 0.36, 0.5645, 0.78, 0.9645, 1.18, 1.261, 1.306], dtype=F64)
    want_z = heights[spheres.links] + spheres.offsets[:, 2]
    torch.testing.assert_close(c[:, 2], want_z, atol=1e-12, rtol=0)
    torch.testing.assert_close(c[:, :2], torch.zeros(20, 2, dtype=F64), atol=1e-12, rtol=0)
    # the flange sphere sits on the end effector
    torch.testing.assert_close(
        c[-1], iiwa.ee_position(torch.zeros(7, dtype=F64)), atol=1e-12, rtol=0
    )


@pytest.mark.parametrize("joint", [0, 1, 3, 5])
def test_spheres_move_rigidly_with_their_links(spheres, iiwa, joint):
    g = torch.Generator().manual_seed(joint)
    lo, hi = iiwa.limits
    q = (lo + (hi - lo) * torch.rand(7, generator=g, dtype=F64)) * 0.7
    delta = 0.4
    q2 = q.clone()
    q2[joint] += delta
    c1, c2 = spheres.centers(q), spheres.centers(q2)
    # joint `joint` moves link index joint + 1; its axis and origin in the world at q
    poses = iiwa.link_poses(q)
    T_link = poses[joint + 1]
    axis_world = T_link[:3, :3] @ torch.tensor(iiwa.joints[joint].axis, dtype=F64)
    origin = T_link[:3, 3]
    R = rodrigues(axis_world, delta)
    distal = spheres.links >= joint + 1
    want = (c1[distal] - origin) @ R.T + origin
    torch.testing.assert_close(c2[distal], want, atol=1e-12, rtol=0)
    torch.testing.assert_close(c2[~distal], c1[~distal], atol=1e-12, rtol=0)


def test_centers_batched_equals_loop_and_dtype(spheres, iiwa):
    g = torch.Generator().manual_seed(1)
    q = torch.rand(3, 4, 7, generator=g, dtype=F64) - 0.5
    c = spheres.centers(q)
    assert c.shape == (3, 4, 20, 3)
    for n in range(3):
        for t in range(4):
            poses = iiwa.link_poses(q[n, t])[spheres.links]  # (P, 4, 4)
            want = (poses[:, :3, :3] @ spheres.offsets[:, :, None]).squeeze(-1) + poses[:, :3, 3]
            torch.testing.assert_close(c[n, t], want, atol=1e-12, rtol=0)
    c32 = spheres.centers(q.float())
    assert c32.dtype == torch.float32
    torch.testing.assert_close(c32.double(), c, atol=1e-5, rtol=0)


def test_planar_spheres_closed_form():
    arm = Planar2Link(1.0, 0.5)
    sp = RobotSpheres(
        arm,
        [
            {"link": "link1", "offset": [0.3, 0.1], "radius": 0.05},
            {"link": "link2", "offset": [0.5, 0.0], "radius": 0.05},
            {"link": "link2", "offset": [0.2, -0.1], "radius": 0.05},
        ],
    )
    q = torch.tensor([[0.3, -1.1], [2.0, 0.7]], dtype=F64)
    c = sp.centers(q)
    assert c.shape == (2, 3, 2)
    for n in range(2):
        a1, a12 = float(q[n, 0]), float(q[n, 0] + q[n, 1])
        elbow = torch.tensor([math.cos(a1), math.sin(a1)], dtype=F64)
        want0 = torch.tensor(
            [0.3 * math.cos(a1) - 0.1 * math.sin(a1), 0.3 * math.sin(a1) + 0.1 * math.cos(a1)],
            dtype=F64,
        )
        want2 = elbow + torch.tensor(
            [0.2 * math.cos(a12) + 0.1 * math.sin(a12), 0.2 * math.sin(a12) - 0.1 * math.cos(a12)],
            dtype=F64,
        )
        torch.testing.assert_close(c[n, 0], want0, atol=1e-12, rtol=0)
        torch.testing.assert_close(c[n, 2], want2, atol=1e-12, rtol=0)
    torch.testing.assert_close(c[:, 1], arm.fk(q), atol=1e-12, rtol=0)  # tip sphere


def test_fit_spheres_spacing_rule(iiwa):
    spec = fit_spheres(iiwa, 0.07, spacing=0.05)
    lengths = {iiwa.link_names[k]: math.dist(j.xyz, (0, 0, 0)) for k, j in enumerate(iiwa.joints)}
    for name in iiwa.link_names[1:-1]:
        offs = [o for link, o in zip(spec.links, spec.offsets, strict=True) if link == name]
        assert len(offs) == math.ceil(lengths[name] / 0.05)
        zs = [0.0] + [o[2] for o in offs[1:]] + [lengths[name]]  # gaps incl. to the next joint
        assert max(b - a for a, b in zip(zs[:-1], zs[1:], strict=True)) <= 0.05 + 1e-12
    assert spec.links.count("iiwa_link_ee") == 1
    assert "iiwa_link_0" not in spec.links
    arm = Planar2Link(1.0, 0.5)
    sp = fit_spheres(arm, 0.1)
    assert sp.links.count("link1") == 10 and sp.links.count("link2") == 6
    tip = RobotSpheres(arm, sp).centers(torch.tensor([0.4, 0.3], dtype=F64))[-1]
    torch.testing.assert_close(tip, arm.fk(torch.tensor([0.4, 0.3], dtype=F64)), atol=1e-12, rtol=0)


def test_yaml_round_trip(tmp_path, iiwa):
    spec = load_sphere_spec(IIWA14_SPHERES)
    out = tmp_path / "s.yaml"
    save_sphere_spec(spec, out, header="test")
    back = load_sphere_spec(out)
    assert back.links == spec.links and back.ignore_pairs == spec.ignore_pairs
    torch.testing.assert_close(
        torch.tensor(back.offsets), torch.tensor(spec.offsets), atol=1e-9, rtol=0
    )
    assert back.radii == spec.radii


def test_fit_tool_writes_loadable_yaml(tmp_path, iiwa):
    spec_file = importlib.util.spec_from_file_location(
        "fit_spheres_tool", REPO / "tools" / "fit_spheres.py"
    )
    tool = importlib.util.module_from_spec(spec_file)
    spec_file.loader.exec_module(tool)
    out = tmp_path / "arm.yaml"
    rc = tool.main(
        [
            str(IIWA14_URDF),
            "--ee-link",
            "iiwa_link_ee",
            "--radius",
            "0.06",
            "--link-radius",
            "iiwa_link_1=0.09",
            "--ignore",
            "iiwa_link_5",
            "iiwa_link_7",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    sp = RobotSpheres(iiwa, out)
    want = fit_spheres(
        iiwa, {n: (0.09 if n == "iiwa_link_1" else 0.06) for n in iiwa.link_names[1:]}
    )
    assert sp.spec.links == want.links and sp.spec.radii == want.radii
    assert sp.spec.ignore_pairs == (("iiwa_link_5", "iiwa_link_7"),)
    assert (
        tool.main(
            [
                str(IIWA14_URDF),
                "--ee-link",
                "nope",
                "--radius",
                "0.06",
                "-o",
                str(tmp_path / "x.yaml"),
            ]
        )
        == 2
    )


def test_reach_bounds_hold_every_sphere(spheres, iiwa):
    lo, hi = spheres.reach_bounds(margin=0.01)
    c = spheres.centers(
        torch.rand(200, 7, generator=torch.Generator().manual_seed(2), dtype=F64) * 6 - 3
    )
    assert bool(((c - spheres.radii[:, None] >= lo) & (c + spheres.radii[:, None] <= hi)).all())
    torch.testing.assert_close(
        hi, torch.full((3,), 1.306 + 0.05 + 0.01, dtype=F64), atol=1e-12, rtol=0
    )


def test_self_collision_pairs_and_distances(spheres, iiwa):
    pairs = spheres.self_collision_pairs(min_link_gap=2)
    li, lj = spheres.links[pairs[:, 0]], spheres.links[pairs[:, 1]]
    assert bool(((li - lj).abs() >= 2).all())
    names = [(spheres.sphere_links[i], spheres.sphere_links[j]) for i, j in pairs.tolist()]
    assert ("iiwa_link_5", "iiwa_link_7") not in names and (
        "iiwa_link_5",
        "iiwa_link_ee",
    ) not in names
    assert ("iiwa_link_1", "iiwa_link_3") in names
    g = torch.Generator().manual_seed(3)
    q = torch.rand(5, 7, generator=g, dtype=F64) * 2 - 1
    d = spheres.self_distances(q, pairs)
    c = spheres.centers(q)
    i, j = pairs[7].tolist()
    want = (c[:, i] - c[:, j]).norm(dim=-1) - spheres.radii[i] - spheres.radii[j]
    torch.testing.assert_close(d[:, 7], want, atol=1e-12, rtol=0)
    # a pair that overlaps at the reference configuration is dropped
    big = RobotSpheres(
        iiwa,
        [
            {"link": "iiwa_link_1", "offset": [0, 0, 0], "radius": 0.3},
            {"link": "iiwa_link_3", "offset": [0, 0, 0], "radius": 0.3},
            {"link": "iiwa_link_6", "offset": [0, 0, 0], "radius": 0.05},
        ],
    )
    assert big.self_collision_pairs().tolist() == [[0, 2], [1, 2]]


@pytest.mark.parametrize(
    "text, match",
    [
        ("spheres:\n  - {link: iiwa_link_9, offset: [0, 0, 0], radius: 0.1}\n", "unknown link"),
        ("spheres:\n  - {link: iiwa_link_1, offset: [0, 0, 0], radius: -0.1}\n", "radius"),
        ("spheres:\n  - {link: iiwa_link_1, offset: [0, 0], radius: 0.1}\n", "needs 3"),
        ("spheres:\n  - {link: iiwa_link_1, radius: 0.1}\n", "missing"),
        ("spheres: []\n", "non-empty"),
        ("spheres:\n  - {link: iiwa_link_1, offset: [0, 0, .nan], radius: 0.1}\n", "finite"),
        ("spheres: [\n", "YAML"),
        ("sphere: []\n", "unknown top-level"),
        (
            "spheres:\n  - {link: iiwa_link_1, offset: [0, 0, 0], radius: 0.1}\n"
            "self_collision: {ignore: [[iiwa_link_1, foo]]}\n",
            "unknown link 'foo'",
        ),
    ],
)
def test_bad_yaml_raises(tmp_path, iiwa, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(UserInputError, match=match) as info:
        RobotSpheres(iiwa, path)
    assert "bad.yaml" in str(info.value)


def test_missing_file_and_bad_q(iiwa, spheres, tmp_path):
    with pytest.raises(UserInputError, match="does not exist"):
        RobotSpheres(iiwa, tmp_path / "nope.yaml")
    with pytest.raises(UserInputError, match=r"\(\.\.\., 7\)"):
        spheres.centers(torch.zeros(3, 6, dtype=F64))
    with pytest.raises(UserInputError, match="unknown link"):
        fit_spheres(iiwa, 0.1, links=["nope"])
    with pytest.raises(UserInputError, match="radius"):
        fit_spheres(iiwa, -0.1)
