"""Serial kinematic chains from URDF: batched forward kinematics and geometric Jacobian.

Used for the 7-DoF KUKA arm of the seed's robot experiments (Sec. 4.3): optimising in joint
space needs forward kinematics "in every cost function evaluation" (Sec. 3.3.2), i.e. for
every sample, time step and iteration, so FK is one batched tensor program over all
configurations at once.

`KinematicChain.from_urdf` reads the URDF twice:

- with its own small `xml.etree` parser, in float64, into a `ChainFK` kernel that does the
  actual computation (pytorch-kinematics parses URDF constants in float32 even after
  ``.to(float64)``, which limits its agreement with closed forms to ~1e-6), and
- with pytorch-kinematics (``build_serial_chain_from_urdf``), kept as `pk_chain` as an
  independent reference; the two must agree on the joints.

Conventions: a pose is a homogeneous ``T_base_link`` (4, 4) mapping link coordinates to
the chain's root link frame. Links are ordered root first, then each child along the path
to the end-effector link (`link_names`); joints are the movable joints on that path, in
the same order (`joint_names`). The Jacobian is the geometric one in the root frame, rows
``[v_x, v_y, v_z, w_x, w_y, w_z]`` (linear first, as in pytorch-kinematics). URDF rules
apply: ``rpy`` is roll-pitch-yaw about fixed axes (R = Rz(yaw) Ry(pitch) Rx(roll)), a
missing ``<axis>`` means (1, 0, 0), ``continuous`` joints have no limits (+-inf).
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import torch

from torch_demoopt.errors import UserInputError

__all__ = ["ChainFK", "KinematicChain", "IIWA14_URDF", "JointSpec"]

#: The KUKA LBR iiwa 14 R820 description shipped with the package (end link "iiwa_link_ee").
IIWA14_URDF = Path(__file__).resolve().parents[1] / "assets" / "kuka_iiwa14" / "iiwa14.urdf"

_MOVABLE = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
_UNSUPPORTED = ("floating", "planar")


@dataclass(frozen=True)
class JointSpec:
    """One joint of a serial chain, as read from the URDF (floats are float64)."""

    name: str
    kind: str  # "revolute", "prismatic" or "fixed" (continuous is revolute without limits)
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]  # unit vector in the child frame
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf


# --------------------------------------------------------------------------- URDF parsing


def _floats(text: str | None, default: tuple[float, ...], what: str, where: str) -> tuple:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        values = ()
    if len(values) != len(default) or not all(math.isfinite(v) for v in values):
        raise UserInputError(
            f"{where}: {what}={text!r} must be {len(default)} finite numbers separated by spaces."
        )
    return values


def _attr_float(elem: ET.Element, key: str, default: float, where: str) -> float:
    text = elem.get(key)
    if text is None:
        return default
    try:
        return float(text)
    except ValueError:
        raise UserInputError(f"{where}: <limit {key}={text!r}> is not a number.") from None


def _parse_joint(elem: ET.Element, where: str) -> JointSpec:
    name = elem.get("name")
    jtype = elem.get("type")
    here = f"{where}, joint {name!r}"
    if name is None or jtype is None:
        raise UserInputError(f"{where}: every <joint> needs name= and type= attributes.")
    parent, child = elem.find("parent"), elem.find("child")
    if parent is None or child is None or parent.get("link") is None or child.get("link") is None:
        raise UserInputError(f"{here}: needs <parent link=...> and <child link=...>.")
    origin = elem.find("origin")
    xyz = _floats(None if origin is None else origin.get("xyz"), (0.0, 0.0, 0.0), "xyz", here)
    rpy = _floats(None if origin is None else origin.get("rpy"), (0.0, 0.0, 0.0), "rpy", here)
    axis_el = elem.find("axis")
    axis = _floats(None if axis_el is None else axis_el.get("xyz"), (1.0, 0.0, 0.0), "axis", here)
    lower, upper, velocity = -math.inf, math.inf, math.inf
    if jtype in _MOVABLE:
        norm = math.sqrt(sum(a * a for a in axis))
        if norm == 0.0:
            raise UserInputError(f"{here}: <axis xyz='0 0 0'> has no direction.")
        axis = tuple(a / norm for a in axis)
        limit = elem.find("limit")
        if limit is not None:
            velocity = _attr_float(limit, "velocity", math.inf, here)
            if jtype != "continuous":
                lower = _attr_float(limit, "lower", 0.0, here)
                upper = _attr_float(limit, "upper", 0.0, here)
                if lower > upper:
                    raise UserInputError(f"{here}: limit lower={lower} > upper={upper}.")
        kind = _MOVABLE[jtype]
    elif jtype == "fixed":
        kind = "fixed"
    elif jtype in _UNSUPPORTED:
        kind = jtype  # rejected only if it lies on the chain's path
    else:
        raise UserInputError(
            f"{here}: unknown joint type {jtype!r}; URDF allows revolute, continuous, "
            "prismatic, fixed, floating, planar."
        )
    return JointSpec(
        name, kind, parent.get("link"), child.get("link"), xyz, rpy, axis, lower, upper, velocity
    )


def parse_urdf_chain(path: str | os.PathLike, ee_link: str) -> tuple[list[str], list[JointSpec]]:
    """Read the serial chain from the URDF root link to ``ee_link``.

    Args:
        path: URDF file.
        ee_link: name of the last link of the chain.

    Returns:
        ``(link_names, joints)``: the L links root first, and the L - 1 joints between
        consecutive links (fixed ones included).

    Raises:
        UserInputError: missing or unparsable file, unknown link (the message lists the
            links), a joint type that cannot be handled on the path, or no movable joint.
    """
    path = Path(path)
    if not path.is_file():
        raise UserInputError(
            f"URDF file not found: '{path}'. Pass the path of a .urdf file (the packaged KUKA "
            f"iiwa 14 is at '{IIWA14_URDF}')."
        )
    where = f"URDF '{path}'"
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, col = exc.position
        raise UserInputError(
            f"{where} is not valid XML (line {line}, column {col}): {exc}. Fix the file; "
            "xacro files must be expanded to plain URDF first."
        ) from None
    if root.tag != "robot":
        raise UserInputError(f"{where}: the top element is <{root.tag}>, a URDF needs <robot>.")

    links = [el.get("name") for el in root.findall("link")]
    if ee_link not in links:
        raise UserInputError(
            f"{where}: no link named {ee_link!r}. Available links: {', '.join(map(repr, links))}."
        )
    joint_to_child: dict[str, JointSpec] = {}
    for elem in root.findall("joint"):
        joint = _parse_joint(elem, where)
        if joint.child in joint_to_child:
            raise UserInputError(
                f"{where}: link {joint.child!r} is the child of two joints "
                f"({joint_to_child[joint.child].name!r} and {joint.name!r}); a URDF is a tree."
            )
        joint_to_child[joint.child] = joint

    # Walk up from the end link; the link without a parent joint is the root.
    chain: list[JointSpec] = []
    link = ee_link
    seen = {link}
    while link in joint_to_child:
        joint = joint_to_child[link]
        chain.append(joint)
        link = joint.parent
        if link in seen:
            raise UserInputError(f"{where}: the joints form a loop through link {link!r}.")
        seen.add(link)
    chain.reverse()
    link_names = [link] + [j.child for j in chain]

    for joint in chain:
        if joint.kind in _UNSUPPORTED:
            raise UserInputError(
                f"{where}: joint {joint.name!r} is of type {joint.kind!r}, which is not "
                "supported; use revolute, continuous, prismatic or fixed joints."
            )
    if not any(j.kind != "fixed" for j in chain):
        raise UserInputError(
            f"{where}: the chain {' -> '.join(link_names)} has no movable joint (revolute, "
            "continuous or prismatic). Choose an ee_link further down the chain or check the "
            "joint types."
        )
    return link_names, chain


# --------------------------------------------------------------------------- FK kernel


def _rpy_matrix(rpy: tuple[float, float, float]) -> torch.Tensor:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rx = torch.tensor([[1, 0, 0], [0, cr, -sr], [0, sr, cr]], dtype=torch.float64)
    ry = torch.tensor([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]], dtype=torch.float64)
    rz = torch.tensor([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]], dtype=torch.float64)
    return rz @ ry @ rx


def _skew(a: torch.Tensor) -> torch.Tensor:
    x, y, z = a.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack(
        [torch.stack([o, -z, y], -1), torch.stack([z, o, -x], -1), torch.stack([-y, x, o], -1)],
        -2,
    )


def _matvec3(a: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    return (a @ v.unsqueeze(-1)).squeeze(-1)


class ChainFK:
    """Batched forward kinematics of a serial chain built from its joint origins and axes.

    ``T_base_link[k] = T_base_link[k-1] @ T_origin[k] @ M_k(q)``, where ``T_origin[k]`` is
    the fixed joint origin (URDF ``<origin>``) and ``M_k`` the rotation about (revolute) or
    translation along (prismatic) the joint axis, identity for fixed joints. Rotations use
    Rodrigues' formula folded into the origin: ``R_origin (I + sin q K + (1 - cos q) K^2)``.

    Args:
        joints: the L - 1 joints from the root link to the end link, in order.
        dtype: dtype of the constants (parsed in float64, then cast).
        device: device of the constants.
    """

    def __init__(
        self,
        joints: list[JointSpec],
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
    ) -> None:
        self.joints = list(joints)
        self.dtype = dtype
        self.device = torch.device(device)
        f64 = dict(dtype=torch.float64)
        rot = torch.stack([_rpy_matrix(j.rpy) for j in joints]) if joints else torch.empty(0, 3, 3)
        trans = torch.tensor([j.xyz for j in joints], **f64).reshape(-1, 3)
        axes = torch.tensor([j.axis for j in joints], **f64).reshape(-1, 3)
        self._movable = [j.kind != "fixed" for j in joints]
        self._dof_of_step = []  # step k -> dof index or -1
        d = 0
        for m in self._movable:
            self._dof_of_step.append(d if m else -1)
            d += int(m)
        self.n_joints = d
        self._revolute = torch.tensor(
            [j.kind == "revolute" for j in joints if j.kind != "fixed"], dtype=torch.bool
        )
        self._identity_rot = [bool(torch.equal(r, torch.eye(3, **f64))) for r in rot]
        mov = torch.tensor(self._movable, dtype=torch.bool)
        k = _skew(axes[mov])  # (D, 3, 3)
        rot_m = rot[mov]
        consts = {
            "rot": rot,  # (L-1, 3, 3) origin rotations
            "rot_m": rot_m,  # (D, 3, 3) origin rotations of the movable joints
            "trans": trans,  # (L-1, 3) origin translations
            "rot_k": rot_m @ k,  # (D, 3, 3)
            "rot_k2": rot_m @ k @ k,  # (D, 3, 3)
            "axis_parent": (rot_m @ axes[mov].unsqueeze(-1)).squeeze(-1),  # (D, 3)
            "axis_child": axes[mov],  # (D, 3)
        }
        self._consts64 = consts
        self._consts = {key: v.to(dtype=dtype, device=self.device) for key, v in consts.items()}
        self._dof_step = [k for k, m in enumerate(self._movable) if m]  # dof -> step

    def to(self, dtype: torch.dtype | None = None, device=None) -> ChainFK:
        """A copy with constants cast from the float64 originals (never a lossy chain)."""
        return ChainFK(
            self.joints,
            dtype=self.dtype if dtype is None else dtype,
            device=self.device if device is None else device,
        )

    def _constants(self, like: torch.Tensor) -> dict[str, torch.Tensor]:
        c = self._consts
        if c["rot"].dtype != like.dtype or c["rot"].device != like.device:
            c = {k: v.to(dtype=like.dtype, device=like.device) for k, v in self._consts64.items()}
        return c

    def frames(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Rotations and origins of all links, batch last ("structure of arrays").

        Args:
            q: (B, D) joint values [rad for revolute, m for prismatic joints]; the constants
                are cast to its dtype and device.

        Returns:
            R (L, 3, 3, B) and t (L, 3, B): ``T_base_link = [R | t]``, links root first;
            views of one (L, 4, 3, B) tensor ``[R^T; t^T]`` per link and configuration
            (`frames_transposed`).
        """
        buf = self.frames_transposed(q)
        return buf[:, :3].transpose(1, 2), buf[:, 3]

    def frames_transposed(self, q: torch.Tensor) -> torch.Tensor:
        """(B, D) joint values -> (L, 4, 3, B): rows 0-2 hold R^T, row 3 holds t^T.

        The batch is the last, contiguous axis, so a 3x3 product is 27 multiply-adds of
        whole (B,) rows: much cheaper than B tiny matrix products (batched GEMM of 3x3
        matrices runs at a small fraction of the machine's speed), and the links are
        stacked once into the output, without a padded (B, L, 4, 4) copy per link
        (measured for the iiwa at B = 3000: 4.0 ms the batch-first kernel, 2.2 ms this
        one). The transposed layout is the one `RobotSpheres.centers` multiplies with.
        """
        c = self._constants(q)
        B = q.shape[0]
        qt = q.transpose(0, 1)  # (D, B)
        s, co = torch.sin(qt)[:, None, None], (1.0 - torch.cos(qt))[:, None, None]
        # Revolute local rotations pre-multiplied by the origin rotation, all dofs at once.
        A = torch.addcmul(
            torch.addcmul(c["rot_m"][..., None], s, c["rot_k"][..., None]),
            co,
            c["rot_k2"][..., None],
        )  # (D, 3, 3, B)
        # one unbind instead of D selects: the backward of each select A[d] zero-fills a
        # gradient of A's whole size (measured: 10 % of a KUKA reward evaluation)
        A = A.unbind(0)
        # the links are collected and stacked once: writing them into slices of one buffer
        # makes autograd copy the whole buffer's gradient once per link on the way back
        # (measured: 44 % of a joint-space optimisation's time, issue 14)
        eye = torch.eye(3, dtype=q.dtype, device=q.device)[..., None].expand(3, 3, B)
        root = torch.cat([eye, q.new_zeros(1, 3, B)])
        links = [root]
        R = None  # None stands for the identity rotation of the root
        p = None  # None stands for the root's origin
        for k, joint in enumerate(self.joints):
            d = self._dof_of_step[k]
            trans = c["trans"][k]
            step = trans[:, None] if R is None else (R * trans[None, :, None]).sum(1)
            p = step.expand(3, B) if p is None else p + step
            if joint.kind == "prismatic":  # translate along the axis given in the joint frame
                a = c["axis_parent"][d]
                step = a[:, None] if R is None else (R * a[None, :, None]).sum(1)
                p = p + step * qt[d]
            if joint.kind == "revolute":
                R = A[d] if R is None else (R[:, :, None] * A[d][None]).sum(1)
            elif not self._identity_rot[k]:
                rot = c["rot"][k]
                R = (
                    rot[..., None].expand(3, 3, B)
                    if R is None
                    else (R[:, :, None] * rot[None, :, :, None]).sum(1)
                )
            rows = eye if R is None else R.transpose(0, 1)
            links.append(torch.cat([rows, p[None]]))
        return torch.stack(links)

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        """Poses of all links.

        Args:
            q: (B, D) joint values [rad for revolute, m for prismatic joints]; the constants
                are cast to its dtype and device.

        Returns:
            (B, L, 4, 4) ``T_base_link``, links root first.
        """
        R, t = self.frames(q)  # (L, 3, 3, B), (L, 3, B)
        B, L = q.shape[0], R.shape[0]
        out = q.new_zeros(B, L, 4, 4)
        out[..., :3, :3] = R.permute(3, 0, 1, 2)
        out[..., :3, 3] = t.permute(2, 0, 1)
        out[..., 3, 3] = 1.0
        return out

    def jacobian(self, q: torch.Tensor) -> torch.Tensor:
        """Geometric Jacobian of the last link's origin, in the root frame.

        Args:
            q: (B, D) joint values.

        Returns:
            (B, 6, D), rows ``[v; w]``.
        """
        return self.pose_jacobian(q)[1]

    def pose_jacobian(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The last link's pose and `jacobian`, from one forward pass.

        Args:
            q: (B, D) joint values.

        Returns:
            T (B, 4, 4) ``T_base_last``, J (B, 6, D) rows ``[v; w]``.
        """
        c = self._constants(q)
        T = self(q)
        R, p = T[..., :3, :3], T[..., :3, 3]
        steps = torch.tensor(self._dof_step, device=q.device)
        R_child = R[:, steps + 1]  # (B, D, 3, 3) frame in which each axis is given
        p_child = p[:, steps + 1]  # (B, D, 3)
        z = _matvec3(R_child, c["axis_child"])  # (B, D, 3)
        rev = self._revolute.to(q.device)[:, None]  # (D, 1)
        lin = torch.where(rev, torch.linalg.cross(z, p[:, -1:, :] - p_child), z)
        ang = torch.where(rev, z, torch.zeros_like(z))
        return T[:, -1], torch.cat([lin, ang], dim=-1).transpose(-1, -2)  # (B, 6, D)


# --------------------------------------------------------------------------- public chain


class KinematicChain:
    """A serial robot read from URDF, with batched FK over any leading batch shape.

    Build it with `from_urdf`. All methods take joint values ``q: (..., D)`` (e.g. a batch
    of trajectories ``(N, T, D)``) and keep the leading shape; results have ``q``'s dtype and
    device (non-tensor input is converted to the chain's dtype and device).
    """

    def __init__(
        self,
        link_names: list[str],
        joints: list[JointSpec],
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
        pk_chain=None,
        source: str = "",
    ) -> None:
        self._link_names = list(link_names)
        self._joints = list(joints)
        self.dtype = dtype
        self.device = torch.device(device)
        self.kernel = ChainFK(joints, dtype=dtype, device=device)
        self.pk_chain = pk_chain
        self.source = source
        movable = [j for j in joints if j.kind != "fixed"]
        self._joint_names = [j.name for j in movable]
        self._lower = torch.tensor([j.lower for j in movable], dtype=torch.float64)
        self._upper = torch.tensor([j.upper for j in movable], dtype=torch.float64)
        self._velocity = torch.tensor([j.velocity for j in movable], dtype=torch.float64)

    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike,
        ee_link: str,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
    ) -> KinematicChain:
        """Load the serial chain from the URDF's root link to ``ee_link``.

        Args:
            path: URDF file (plain URDF; expand xacro first).
            ee_link: name of the end-effector link, e.g. ``"iiwa_link_ee"``.
            dtype: dtype of `limits`, of the reference `pk_chain` and of non-tensor inputs.
            device: device of the same.

        Raises:
            UserInputError: missing or unparsable file, unknown ``ee_link`` (the message
                lists the links), no movable joint on the chain, or a file that
                pytorch-kinematics cannot read.
        """
        link_names, joints = parse_urdf_chain(path, ee_link)
        pk_chain = _build_pk_chain(Path(path), ee_link, dtype, device)
        chain = cls(
            link_names, joints, dtype=dtype, device=device, pk_chain=pk_chain, source=str(path)
        )
        pk_names = list(pk_chain.get_joint_parameter_names())
        if pk_names != chain.joint_names:
            raise UserInputError(
                f"URDF '{path}': pytorch-kinematics reads the joints {pk_names} but the "
                f"float64 parser reads {chain.joint_names} on the path to {ee_link!r}. The file "
                "is ambiguous (e.g. several root links); give it a single root."
            )
        return chain

    def __repr__(self) -> str:
        return (
            f"KinematicChain({self.source!r}, {self.link_names[0]!r} -> {self.link_names[-1]!r}, "
            f"n_joints={self.n_joints})"
        )

    @property
    def n_joints(self) -> int:
        """D, the number of movable joints."""
        return len(self._joint_names)

    @property
    def joint_names(self) -> list[str]:
        """Movable joints from root to end effector; the order of the last axis of ``q``."""
        return list(self._joint_names)

    @property
    def link_names(self) -> list[str]:
        """The L links from root to end effector; the order of `link_poses`' link axis."""
        return list(self._link_names)

    @property
    def joints(self) -> list[JointSpec]:
        """All L - 1 joints on the chain (fixed ones included), as parsed."""
        return list(self._joints)

    @property
    def limits(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Position limits ``(lower (D,), upper (D,))`` [rad or m]; +-inf where none."""
        return (
            self._lower.to(dtype=self.dtype, device=self.device),
            self._upper.to(dtype=self.dtype, device=self.device),
        )

    @property
    def velocity_limits(self) -> torch.Tensor:
        """(D,) maximum joint speed [rad/s or m/s]; inf where the URDF gives none."""
        return self._velocity.to(dtype=self.dtype, device=self.device)

    def _flatten(self, q) -> tuple[torch.Tensor, tuple[int, ...]]:
        if not isinstance(q, torch.Tensor):
            q = torch.as_tensor(q, dtype=self.dtype, device=self.device)
        if not q.is_floating_point():
            q = q.to(dtype=self.dtype, device=self.device)
        if q.ndim == 0 or q.shape[-1] != self.n_joints:
            raise UserInputError(
                f"{self!r}: q must have shape (..., {self.n_joints}) with the joints "
                f"{self.joint_names} in the last axis, got shape {tuple(q.shape)}."
            )
        return q.reshape(-1, self.n_joints), tuple(q.shape[:-1])

    def link_poses(self, q) -> torch.Tensor:
        """Poses of all links.

        Args:
            q: (..., D) joint values [rad; m for prismatic joints].

        Returns:
            (..., L, 4, 4) ``T_base_link`` in the order of `link_names` (root first).
        """
        flat, batch = self._flatten(q)
        out = self.kernel(flat)  # (B, L, 4, 4)
        return out.reshape(*batch, *out.shape[1:])

    def fk(self, q) -> torch.Tensor:
        """End-effector pose.

        Args:
            q: (..., D) joint values [rad].

        Returns:
            (..., 4, 4) ``T_base_ee``.
        """
        return self.link_poses(q)[..., -1, :, :]

    def ee_position(self, q) -> torch.Tensor:
        """End-effector position.

        Args:
            q: (..., D) joint values [rad].

        Returns:
            (..., 3) position [m] in the root frame.
        """
        flat, batch = self._flatten(q)
        return self.kernel.frames(flat)[1][-1].T.reshape(*batch, 3)

    def jacobian(self, q) -> torch.Tensor:
        """Geometric Jacobian of the end effector in the root frame.

        Args:
            q: (..., D) joint values [rad].

        Returns:
            (..., 6, D): rows ``[v_x, v_y, v_z, w_x, w_y, w_z]`` per unit joint velocity,
            i.e. [m/rad] for the linear and [rad/rad] for the angular rows.
        """
        flat, batch = self._flatten(q)
        return self.kernel.jacobian(flat).reshape(*batch, 6, self.n_joints)


def _build_pk_chain(path: Path, ee_link: str, dtype: torch.dtype, device):
    # Imported here: pytorch-kinematics pulls in matplotlib, which planar-only users
    # should not pay for.
    import pytorch_kinematics as pk

    try:
        chain = pk.build_serial_chain_from_urdf(path.read_text(), ee_link)
    except Exception as exc:  # its parser raises many exception types
        raise UserInputError(
            f"URDF '{path}': pytorch-kinematics cannot build the chain to {ee_link!r}: "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    return chain.to(dtype=dtype, device=device)
