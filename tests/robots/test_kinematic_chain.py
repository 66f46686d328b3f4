"""KinematicChain / ChainFK: the packaged iiwa URDF against hand-computed poses, the
float64 kernel against pytorch-kinematics, Jacobian against finite differences, and
UserInputErrors for bad URDFs."""

import math

import pytest
import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.robots import IIWA14_URDF, KinematicChain

F64 = torch.float64
DEG = math.pi / 180


@pytest.fixture(scope="module")
def iiwa():
    return KinematicChain.from_urdf(IIWA14_URDF, "iiwa_link_ee")


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=F64)


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=F64)


def q_deg(**joints):
    q = torch.zeros(7, dtype=F64)
    for k, v in joints.items():
        q[int(k[1:]) - 1] = v * DEG
    return q


def test_iiwa_structure(iiwa):
    assert iiwa.n_joints == 7
    assert iiwa.joint_names == [f"iiwa_joint_{i}" for i in range(1, 8)]
    assert iiwa.link_names == [f"iiwa_link_{i}" for i in range(8)] + ["iiwa_link_ee"]
    lo, hi = iiwa.limits
    expect = torch.tensor([170, 120, 170, 120, 170, 120, 175], dtype=F64) * DEG
    torch.testing.assert_close(hi, expect, atol=1e-15, rtol=0)
    torch.testing.assert_close(lo, -expect, atol=1e-15, rtol=0)
    vel = torch.tensor([85, 85, 100, 75, 130, 135, 135], dtype=F64) * DEG
    torch.testing.assert_close(iiwa.velocity_limits, vel, atol=1e-15, rtol=0)


def test_iiwa_zero_configuration(iiwa):
    T = iiwa.link_poses(torch.zeros(7, dtype=F64))
    assert T.shape == (9, 4, 4)
    heights = torch.tensor([0.0, 0.1575, 0.36, 0.5645, 0.78, 0.9645, 1.18, 1.261, 1.306], dtype=F64)
    expect = torch.eye(4, dtype=F64).repeat(9, 1, 1)
    expect[:, 2, 3] = heights
    torch.testing.assert_close(T, expect, atol=1e-12, rtol=0)
    torch.testing.assert_close(
        iiwa.ee_position(torch.zeros(7, dtype=F64)),
        torch.tensor([0.0, 0.0, 1.306], dtype=F64),
        atol=1e-12,
        rtol=0,
    )


# (joint angles in degrees, flange position [m], flange rotation)
HAND = [
    (dict(q1=90), (0.0, 0.0, 1.306), rot_z(math.pi / 2)),
    # q2 tips everything above the J2 axis (z = 0.36) towards +x: 1.306 - 0.36 = 0.946
    (dict(q2=90), (0.946, 0.0, 0.36), rot_y(math.pi / 2)),
    (dict(q1=90, q2=90), (0.0, 0.946, 0.36), rot_z(math.pi / 2) @ rot_y(math.pi / 2)),
    # J4 turns about -y: the forearm (0.526 m above z = 0.78) folds towards -x
    (dict(q4=90), (-0.526, 0.0, 0.78), rot_y(-math.pi / 2)),
    # upper arm horizontal (0.42 m to J4), forearm back upright
    (dict(q2=90, q4=90), (0.42, 0.0, 0.36 + 0.526), torch.eye(3, dtype=F64)),
    # J6 tips the 0.126 m wrist towards +x
    (dict(q6=90), (0.126, 0.0, 1.18), rot_y(math.pi / 2)),
    (dict(q3=30, q5=-40, q7=50), (0.0, 0.0, 1.306), rot_z(40 * DEG)),
]


@pytest.mark.parametrize("joints, pos, rot", HAND)
def test_iiwa_hand_computed_flange(iiwa, joints, pos, rot):
    T = iiwa.fk(q_deg(**joints))
    torch.testing.assert_close(T[:3, 3], torch.tensor(pos, dtype=F64), atol=1e-12, rtol=0)
    torch.testing.assert_close(T[:3, :3], rot, atol=1e-12, rtol=0)
    torch.testing.assert_close(T[3], torch.tensor([0, 0, 0, 1.0], dtype=F64), atol=0, rtol=0)


def _random_q(shape, chain, seed, dtype=F64):
    g = torch.Generator().manual_seed(seed)
    lo, hi = chain.limits
    u = torch.rand(*shape, chain.n_joints, generator=g, dtype=F64)
    return (lo + u * (hi - lo)).to(dtype)


def _pk_link_poses(chain, q):
    """pytorch-kinematics reference in our link order; it wants (B, D)."""
    flat = q.reshape(-1, chain.n_joints)
    frames = chain.pk_chain.forward_kinematics_tensor(flat)  # (frames, B, 4, 4)
    idx = [chain.pk_chain.frame_to_idx[name] for name in chain.link_names]
    return frames[idx].transpose(0, 1).reshape(*q.shape[:-1], len(idx), 4, 4)


def test_kernel_equals_pytorch_kinematics(iiwa):
    q = _random_q((4, 25), iiwa, seed=0)  # (N, T, D)
    ours = iiwa.link_poses(q)
    assert ours.shape == (4, 25, 9, 4, 4)
    # pk keeps the URDF constants in float32, so agreement is ~1e-7, not 1e-15
    torch.testing.assert_close(ours, _pk_link_poses(iiwa, q), atol=1e-5, rtol=0)
    torch.testing.assert_close(iiwa.fk(q), ours[..., -1, :, :], atol=0, rtol=0)
    torch.testing.assert_close(iiwa.ee_position(q), ours[..., -1, :3, 3], atol=0, rtol=0)


def test_batched_equals_per_sample(iiwa):
    q = _random_q((6,), iiwa, seed=1)
    batched = iiwa.link_poses(q)
    single = torch.stack([iiwa.link_poses(qi) for qi in q])
    torch.testing.assert_close(batched, single, atol=1e-15, rtol=0)


def test_float32(iiwa):
    q64 = _random_q((50,), iiwa, seed=2)
    chain32 = KinematicChain.from_urdf(IIWA14_URDF, "iiwa_link_ee", dtype=torch.float32)
    out32 = chain32.link_poses(q64.float())
    assert out32.dtype == torch.float32
    torch.testing.assert_close(out32.double(), iiwa.link_poses(q64), atol=2e-6, rtol=0)
    # the float64 chain follows a float32 input
    assert iiwa.link_poses(q64.float()).dtype == torch.float32
    assert chain32.limits[0].dtype == torch.float32
    assert chain32.jacobian(q64.float()).dtype == torch.float32


def test_rotations_are_orthonormal(iiwa):
    R = iiwa.link_poses(_random_q((100,), iiwa, seed=3))[..., :3, :3]
    eye = torch.eye(3, dtype=F64).expand_as(R)
    torch.testing.assert_close(R @ R.transpose(-1, -2), eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(
        torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=F64), atol=1e-12, rtol=0
    )


def _fd_jacobian(chain, q, h=1e-6):
    """Central differences: position rows, and angular velocity from dR R^T."""
    cols = []
    for e in torch.eye(chain.n_joints, dtype=F64):
        Tp, Tm = chain.fk(q + h * e), chain.fk(q - h * e)
        v = (Tp[..., :3, 3] - Tm[..., :3, 3]) / (2 * h)
        dR = (Tp[..., :3, :3] - Tm[..., :3, :3]) / (2 * h)
        W = dR @ chain.fk(q)[..., :3, :3].transpose(-1, -2)  # skew(w)
        w = torch.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], dim=-1)
        cols.append(torch.cat([v, w], dim=-1))
    return torch.stack(cols, dim=-1)


def test_jacobian_matches_finite_differences_and_pk(iiwa):
    q = _random_q((2, 5), iiwa, seed=4)
    J = iiwa.jacobian(q)
    assert J.shape == (2, 5, 6, 7)
    torch.testing.assert_close(J, _fd_jacobian(iiwa, q), atol=1e-8, rtol=0)
    J_pk = iiwa.pk_chain.jacobian(q.reshape(-1, 7)).reshape(2, 5, 6, 7)
    torch.testing.assert_close(J, J_pk, atol=1e-5, rtol=0)
    # the IK's one forward pass: the last link's pose and the same Jacobian
    T, J_one = iiwa.kernel.pose_jacobian(q.reshape(-1, 7))
    torch.testing.assert_close(T, iiwa.kernel(q.reshape(-1, 7))[:, -1], atol=0, rtol=0)
    torch.testing.assert_close(J_one, J.reshape(-1, 6, 7), atol=0, rtol=0)


def test_autograd_through_fk(iiwa):
    q = _random_q((3,), iiwa, seed=5).requires_grad_(True)
    assert torch.autograd.gradcheck(iiwa.ee_position, (q,))
    # the gradient of the flange height is the v_z row of the Jacobian
    (g,) = torch.autograd.grad(iiwa.ee_position(q)[..., 2].sum(), q)
    torch.testing.assert_close(g, iiwa.jacobian(q.detach())[:, 2, :], atol=1e-12, rtol=0)


def test_list_input_and_wrong_width(iiwa):
    T = iiwa.fk([0.0] * 7)
    assert T.dtype == F64
    with pytest.raises(UserInputError, match=r"\(\.\.\., 7\)"):
        iiwa.fk(torch.zeros(3, 6))


# ------------------------------------------------------------------ general URDF features

GENERAL_URDF = """<?xml version="1.0"?>
<robot name="mixed">
  <link name="base"/>
  <link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="tool"/>
  <link name="side"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="a"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.7 1.1"/>
    <axis xyz="1 2 -0.5"/>
    <limit lower="-1" upper="1.5" velocity="2" effort="1"/>
  </joint>
  <joint name="jfix" type="fixed">
    <parent link="a"/><child link="b"/>
    <origin xyz="0 0.25 0" rpy="1.5707963 0 0.4"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="b"/><child link="c"/>
    <origin xyz="0.05 0 0.1" rpy="0 0.5 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.4" velocity="0.5" effort="1"/>
  </joint>
  <joint name="j3" type="continuous">
    <parent link="c"/><child link="d"/>
    <origin xyz="0.2 0.1 0" rpy="-0.2 0.1 2.0"/>
    <axis xyz="0 1 1"/>
  </joint>
  <joint name="jtool" type="fixed">
    <parent link="d"/><child link="tool"/>
    <origin xyz="0 0 0.12"/>
  </joint>
  <joint name="jside" type="revolute">
    <parent link="a"/><child link="side"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def general(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "mixed.urdf"
    path.write_text(GENERAL_URDF)
    return KinematicChain.from_urdf(path, "tool")


def test_general_urdf_structure(general):
    # the branch "side" is not on the path to "tool"
    assert general.link_names == ["base", "a", "b", "c", "d", "tool"]
    assert general.joint_names == ["j1", "j2", "j3"]
    lo, hi = general.limits
    torch.testing.assert_close(lo, torch.tensor([-1.0, 0.0, -math.inf], dtype=F64))
    torch.testing.assert_close(hi, torch.tensor([1.5, 0.4, math.inf], dtype=F64))


def test_general_urdf_equals_pytorch_kinematics(general):
    g = torch.Generator().manual_seed(6)
    q = torch.rand(40, 3, generator=g, dtype=F64) * 2 - 1
    torch.testing.assert_close(general.link_poses(q), _pk_link_poses(general, q), atol=1e-5, rtol=0)
    torch.testing.assert_close(general.jacobian(q), _fd_jacobian(general, q), atol=1e-8, rtol=0)


def test_prismatic_moves_along_its_axis(general):
    q0 = torch.tensor([0.3, 0.0, -0.4], dtype=F64)
    q1 = torch.tensor([0.3, 0.25, -0.4], dtype=F64)
    T0, T1 = general.link_poses(q0), general.link_poses(q1)
    # link "c" (index 3) moves by 0.25 along its own z axis, and keeps its orientation
    torch.testing.assert_close(T1[3, :3, 3] - T0[3, :3, 3], 0.25 * T0[3, :3, 2], atol=1e-12, rtol=0)
    torch.testing.assert_close(T1[3, :3, :3], T0[3, :3, :3], atol=1e-12, rtol=0)


# ------------------------------------------------------------------ bad input


def test_missing_file(tmp_path):
    with pytest.raises(UserInputError, match="not found"):
        KinematicChain.from_urdf(tmp_path / "nope.urdf", "tool")


def test_unknown_ee_link_lists_links():
    with pytest.raises(UserInputError, match="iiwa_link_flange.*'iiwa_link_ee'"):
        KinematicChain.from_urdf(IIWA14_URDF, "iiwa_link_flange")


def test_no_movable_joints(tmp_path):
    path = tmp_path / "fixed.urdf"
    path.write_text(
        '<robot name="r"><link name="a"/><link name="b"/>'
        '<joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>'
    )
    with pytest.raises(UserInputError, match="no movable joint"):
        KinematicChain.from_urdf(path, "b")


def test_unparsable_file(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text('<robot name="r"><link name="a">\n<joint</robot>')
    with pytest.raises(UserInputError, match="not valid XML.*line 2"):
        KinematicChain.from_urdf(path, "a")


def test_not_a_robot(tmp_path):
    path = tmp_path / "scene.xml"
    path.write_text("<mujoco><worldbody/></mujoco>")
    with pytest.raises(UserInputError, match="<robot>"):
        KinematicChain.from_urdf(path, "a")


def test_bad_numbers_and_unsupported_joint(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text(
        '<robot name="r"><link name="a"/><link name="b"/>'
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<origin xyz="0 0 x"/><axis xyz="0 0 1"/></joint></robot>'
    )
    with pytest.raises(UserInputError, match="joint 'j'.*xyz"):
        KinematicChain.from_urdf(path, "b")
    path.write_text(
        '<robot name="r"><link name="a"/><link name="b"/>'
        '<joint name="j" type="floating"><parent link="a"/><child link="b"/></joint></robot>'
    )
    with pytest.raises(UserInputError, match="floating"):
        KinematicChain.from_urdf(path, "b")
