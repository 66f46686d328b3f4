"""Collision spheres attached to robot links, evaluated by batched forward kinematics.

The seed checks only the end effector against obstacles and reports the consequence
(Sec. 4.3, Fig. 4.22b: the hand clears the obstacle, the arm hits it) and proposes to
approximate the arm's geometry as STOMP does (Sec. 4.4, future work). Here the arm is a set
of spheres: sphere p is rigidly attached to link ``link[p]`` at ``offset[p]`` (link
coordinates) with radius ``radius[p]``, so its world centre is

    c_p(q) = R_world_link(q) offset_p + t_world_link(q)

and the obstacle term of seed eq. 3.2 is evaluated on the sphere *surface* distance
``sdf(c_p) - radius_p`` (see `torch_demoopt.costs.robot_obstacle`).

Robots:
- `KinematicChain` (URDF): the links are its `link_names`, frames from `link_poses`;
  offsets are 3-D.
- `Planar2Link`: two links named ``"link1"`` (frame at the base, x along the first link,
  angle q1) and ``"link2"`` (frame at the elbow, x along the second link, angle q1 + q2);
  offsets are 2-D, so the "spheres" are circles in the plane.

A sphere set is written as YAML (one entry per sphere)::

    spheres:
      - {link: iiwa_link_1, offset: [0.0, 0.0, 0.0], radius: 0.08}
    self_collision:          # optional
      ignore: [[iiwa_link_5, iiwa_link_7]]

`fit_spheres` places spheres along the segment between consecutive joint origins of each
link, which is how `tools/fit_spheres.py` writes such a file for a user URDF.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.robots.chain import KinematicChain
from torch_demoopt.robots.planar import Planar2Link

__all__ = [
    "IIWA14_SPHERES",
    "PLANAR_LINKS",
    "RobotSpheres",
    "SphereSpec",
    "fit_spheres",
    "load_sphere_spec",
    "save_sphere_spec",
    "sphere_spec_from_dict",
]

#: Collision spheres of the shipped KUKA LBR iiwa 14 (`IIWA14_URDF`), links 1..7 and flange.
IIWA14_SPHERES = Path(__file__).resolve().parents[1] / "assets" / "kuka_iiwa14" / "spheres.yaml"

#: Link names of `Planar2Link` for sphere specs.
PLANAR_LINKS = ("link1", "link2")

_ENTRY_KEYS = {"link", "offset", "radius"}
_TOP_KEYS = {"robot", "urdf", "ee_link", "spheres", "self_collision", "note"}


@dataclass(frozen=True)
class SphereSpec:
    """Sphere set independent of a robot instance (what a YAML file holds).

    links: (P,) link name of each sphere.
    offsets: (P,) centre in the link frame [m], 3 numbers (URDF) or 2 (planar).
    radii: (P,) radius [m], > 0.
    ignore_pairs: link-name pairs never checked against each other for self-collision.
    source: where the spec came from (a file path), for error messages.
    """

    links: tuple[str, ...]
    offsets: tuple[tuple[float, ...], ...]
    radii: tuple[float, ...]
    ignore_pairs: tuple[tuple[str, str], ...] = ()
    source: str = "<spheres>"

    def __len__(self) -> int:
        return len(self.links)


# --------------------------------------------------------------------------- parsing


def _finite_float(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise UserInputError(f"{what} must be a finite number, got {value!r}.")
    return float(value)


def sphere_spec_from_dict(data, source: str = "<spheres>") -> SphereSpec:
    """Validate a parsed sphere file (see the module docstring for the format).

    Args:
        data: the mapping read from YAML (``spheres`` list plus optional keys).
        source: file name used in error messages.

    Raises:
        UserInputError: naming the file, the entry index and the offending value.
    """
    if not isinstance(data, Mapping):
        raise UserInputError(
            f"sphere file {source}: expected a mapping with a 'spheres' list at the top level, "
            f"got {type(data).__name__}."
        )
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise UserInputError(
            f"sphere file {source}: unknown top-level key(s) {sorted(unknown)}; allowed are "
            f"{sorted(_TOP_KEYS)}."
        )
    entries = data.get("spheres")
    if not isinstance(entries, Sequence) or isinstance(entries, (str, bytes)) or not entries:
        raise UserInputError(
            f"sphere file {source}: 'spheres' must be a non-empty list of "
            "{link, offset, radius} entries."
        )
    links, offsets, radii = [], [], []
    for i, e in enumerate(entries):
        where = f"sphere file {source}, sphere {i}"
        if not isinstance(e, Mapping):
            raise UserInputError(
                f"{where}: expected a mapping {{link, offset, radius}}, got {e!r}."
            )
        missing, extra = _ENTRY_KEYS - set(e), set(e) - _ENTRY_KEYS
        if missing or extra:
            raise UserInputError(
                f"{where}: needs exactly the keys link, offset, radius "
                f"(missing {sorted(missing)}, unknown {sorted(extra)})."
            )
        if not isinstance(e["link"], str) or not e["link"]:
            raise UserInputError(f"{where}: link must be a link name, got {e['link']!r}.")
        off = e["offset"]
        if not isinstance(off, Sequence) or isinstance(off, (str, bytes)) or len(off) not in (2, 3):
            raise UserInputError(
                f"{where}: offset must be [x, y, z] (or [x, y] for a planar arm) in metres in "
                f"the link frame, got {off!r}."
            )
        off = tuple(_finite_float(v, f"{where}: offset entry") for v in off)
        r = _finite_float(e["radius"], f"{where}: radius")
        if r <= 0:
            raise UserInputError(f"{where}: radius must be > 0 [m], got {r}.")
        links.append(e["link"])
        offsets.append(off)
        radii.append(r)
    dims = {len(o) for o in offsets}
    if len(dims) != 1:
        raise UserInputError(
            f"sphere file {source}: offsets mix 2-D and 3-D entries; use one dimension for all."
        )
    ignore = []
    sc = data.get("self_collision") or {}
    if not isinstance(sc, Mapping) or set(sc) - {"ignore"}:
        raise UserInputError(
            f"sphere file {source}: self_collision must be a mapping with only the key "
            f"'ignore' (a list of [link_a, link_b] pairs), got {sc!r}."
        )
    for j, pair in enumerate(sc.get("ignore") or []):
        if (
            not isinstance(pair, Sequence)
            or isinstance(pair, (str, bytes))
            or len(pair) != 2
            or not all(isinstance(n, str) for n in pair)
        ):
            raise UserInputError(
                f"sphere file {source}: self_collision.ignore[{j}] must be a pair of link "
                f"names, got {pair!r}."
            )
        ignore.append((pair[0], pair[1]))
    return SphereSpec(tuple(links), tuple(offsets), tuple(radii), tuple(ignore), source)


def load_sphere_spec(path: str | os.PathLike) -> SphereSpec:
    """Read a sphere YAML file.

    Args:
        path: the YAML file.

    Raises:
        UserInputError: missing or unreadable file, bad YAML, or a bad entry.
    """
    import yaml

    path = Path(path)
    if not path.is_file():
        raise UserInputError(
            f"sphere file {path} does not exist. Give the path of a spheres YAML, or write one "
            "for your URDF with tools/fit_spheres.py."
        )
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise UserInputError(f"sphere file {path}: cannot be read as YAML: {exc}") from exc
    return sphere_spec_from_dict(data, str(path))


def save_sphere_spec(spec: SphereSpec, path: str | os.PathLike, header: str = "") -> None:
    """Write `spec` as YAML (one flow-style line per sphere), with `header` as comments."""
    lines = [f"# {h}".rstrip() for h in header.splitlines()] if header else []
    lines.append("spheres:")
    for link, off, r in zip(spec.links, spec.offsets, spec.radii, strict=True):
        off_s = ", ".join(f"{v:.9g}" for v in off)
        lines.append(f"  - {{link: {link}, offset: [{off_s}], radius: {r:.9g}}}")
    if spec.ignore_pairs:
        lines.append("self_collision:")
        lines.append("  ignore:")
        lines.extend(f"    - [{a}, {b}]" for a, b in spec.ignore_pairs)
    Path(path).write_text("\n".join(lines) + "\n")


# --------------------------------------------------------------------------- fitting


def _robot_links(robot) -> list[str]:
    if isinstance(robot, Planar2Link):
        return list(PLANAR_LINKS)
    if isinstance(robot, KinematicChain):
        return robot.link_names
    raise UserInputError(
        f"collision spheres need a Planar2Link or a KinematicChain, got {type(robot).__name__}."
    )


def fit_spheres(
    robot,
    radius: float | Mapping[str, float],
    spacing: float | None = None,
    links: Sequence[str] | None = None,
) -> SphereSpec:
    """Spheres along each link's segment between its joint origin and the next one.

    On link k the segment runs from the link's origin to the origin of link k+1 (for a
    URDF: the child joint's ``<origin xyz>``, in link k's frame). It gets
    ``n = ceil(length / spacing)`` spheres at ``i * length / n``, i = 0..n-1, so
    neighbouring centres are at most `spacing` apart and every joint origin carries the
    first sphere of the link it moves. The end point of the chain (the end-effector origin
    or the planar tip) always gets a sphere. A link of zero length (coincident frames) gets
    none, since the next link's first sphere sits on the same point.

    Args:
        robot: `KinematicChain` or `Planar2Link`.
        radius: sphere radius [m], one number or ``{link name: radius}`` for every link used.
        spacing: largest distance between neighbouring centres on a link [m]; default each
            link's radius (the spheres then cover a capsule of radius >= 0.87 radius).
        links: links to cover; default every link but the root (the fixed base) for a
            chain, both links for the planar arm.

    Returns:
        a `SphereSpec`; `save_sphere_spec` writes it as YAML.
    """
    names = _robot_links(robot)
    if isinstance(robot, Planar2Link):
        segments = {"link1": (robot.l1, 0.0), "link2": (robot.l2, 0.0)}
        default_links = list(PLANAR_LINKS)
        end_link, end_point = "link2", (robot.l2, 0.0)
    else:
        joints = robot.joints  # joint k connects link_names[k] -> link_names[k + 1]
        segments = {names[k]: joints[k].xyz for k in range(len(joints))}
        default_links = names[1:]
        end_link, end_point = names[-1], (0.0, 0.0, 0.0)
    use = list(default_links if links is None else links)
    for name in use:
        if name not in names:
            raise UserInputError(f"fit_spheres: unknown link {name!r}; the robot has {names}.")
    if isinstance(radius, Mapping):
        missing = [n for n in use if n not in radius]
        if missing:
            raise UserInputError(f"fit_spheres: no radius given for link(s) {missing}.")
        radii = {n: _finite_float(radius[n], f"fit_spheres: radius of {n}") for n in use}
    else:
        r = _finite_float(radius, "fit_spheres: radius")
        radii = dict.fromkeys(use, r)
    bad = {n: r for n, r in radii.items() if r <= 0}
    if bad:
        raise UserInputError(f"fit_spheres: every radius must be > 0 [m], got {bad}.")
    if spacing is not None and not _finite_float(spacing, "fit_spheres: spacing") > 0:
        raise UserInputError(f"fit_spheres: spacing must be > 0 [m], got {spacing}.")

    out_links, out_offsets, out_radii = [], [], []
    for name in names:
        if name not in use:
            continue
        r = radii[name]
        step = r if spacing is None else float(spacing)
        seg = segments.get(name)
        centres: list[tuple[float, ...]] = []
        if seg is not None:
            length = math.sqrt(sum(v * v for v in seg))
            if length > 1e-9:
                n = max(1, math.ceil(length / step - 1e-9))
                centres = [tuple(v * i / n for v in seg) for i in range(n)]
        if name == end_link:
            centres.append(tuple(end_point))
        for c in centres:
            out_links.append(name)
            out_offsets.append(tuple(0.0 if abs(v) < 1e-12 else v for v in c))
            out_radii.append(r)
    if not out_links:
        raise UserInputError(f"fit_spheres: the links {use} have no length; nothing to cover.")
    return SphereSpec(tuple(out_links), tuple(out_offsets), tuple(out_radii), (), "fit_spheres")


# --------------------------------------------------------------------------- spheres


class RobotSpheres:
    """A sphere set bound to a robot: world centres for batches of configurations.

    Args:
        robot: `KinematicChain` or `Planar2Link`.
        spec: a `SphereSpec`, a YAML path, or a list of ``{link, offset, radius}`` dicts.

    Raises:
        UserInputError: a link the robot does not have (the message lists its links), an
            offset of the wrong dimension, or any error of `load_sphere_spec`.

    Attributes:
        radii: (P,) float64 [m].
        links: (P,) long, index of each sphere's link in `link_names`.
        offsets: (P, dim) float64 [m], centres in the link frames.
        dim: 3 for a chain, 2 for the planar arm.
    """

    def __init__(self, robot, spec) -> None:
        if isinstance(spec, (str, os.PathLike)):
            spec = load_sphere_spec(spec)
        elif not isinstance(spec, SphereSpec):
            spec = sphere_spec_from_dict({"spheres": spec})
        self.robot = robot
        self.spec = spec
        self.link_names = _robot_links(robot)
        self.dim = 2 if isinstance(robot, Planar2Link) else 3
        index = {n: i for i, n in enumerate(self.link_names)}
        for i, (link, off) in enumerate(zip(spec.links, spec.offsets, strict=True)):
            if link not in index:
                raise UserInputError(
                    f"sphere file {spec.source}, sphere {i}: unknown link {link!r}; the robot's "
                    f"links are {self.link_names}."
                )
            if len(off) != self.dim:
                raise UserInputError(
                    f"sphere file {spec.source}, sphere {i}: offset {list(off)} has {len(off)} "
                    f"numbers but this robot needs {self.dim}."
                )
        for a, b in spec.ignore_pairs:
            for n in (a, b):
                if n not in index:
                    raise UserInputError(
                        f"sphere file {spec.source}: self_collision.ignore names unknown link "
                        f"{n!r}; the robot's links are {self.link_names}."
                    )
        f64 = dict(dtype=torch.float64)
        self.links = torch.tensor([index[n] for n in spec.links], dtype=torch.long)
        self.offsets = torch.tensor(spec.offsets, **f64).reshape(-1, self.dim)
        self.radii = torch.tensor(spec.radii, **f64)
        self._cache: dict = {}

    @classmethod
    def from_yaml(cls, robot, path: str | os.PathLike) -> RobotSpheres:
        return cls(robot, load_sphere_spec(path))

    def __len__(self) -> int:
        return int(self.radii.shape[0])

    def __repr__(self) -> str:
        links = sorted(set(self.spec.links))
        return f"RobotSpheres({len(self)} spheres on {links}, from {self.spec.source})"

    @property
    def n_joints(self) -> int:
        return self.robot.n_joints

    @property
    def sphere_links(self) -> list[str]:
        """(P,) link name of each sphere."""
        return list(self.spec.links)

    def _consts(self, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        key = (like.dtype, like.device)
        c = self._cache.get(key)
        if c is None:
            c = (
                self.links.to(like.device),
                self.offsets.to(dtype=like.dtype, device=like.device),
                self.radii.to(dtype=like.dtype, device=like.device),
            )
            self._cache[key] = c
        return c

    def _placement(self, like: torch.Tensor, L: int) -> torch.Tensor:
        """(L*4, P): column p holds (offset_p, 1) in the rows of link_p, zeros elsewhere."""
        key = ("placement", like.dtype, like.device, L)
        H = self._cache.get(key)
        if H is None:
            P = len(self)
            H = torch.zeros(L, 4, P, dtype=torch.float64)
            cols = torch.arange(P)
            H[self.links, :3, cols] = self.offsets
            H[self.links, 3, cols] = 1.0
            H = H.reshape(L * 4, P).to(dtype=like.dtype, device=like.device)
            self._cache[key] = H
        return H

    def radii_like(self, q: torch.Tensor) -> torch.Tensor:
        """(P,) radii [m] in q's dtype and device."""
        return self._consts(q)[2]

    def centers(self, q: torch.Tensor) -> torch.Tensor:
        """World (robot base frame) centres of all spheres.

        Args:
            q: (..., D) joint angles [rad], e.g. trajectories (N, T, D).

        Returns:
            (..., P, dim) centres [m], in q's dtype and device.
        """
        if not isinstance(q, torch.Tensor):
            q = torch.as_tensor(q, dtype=torch.float64)
        if not q.is_floating_point():
            q = q.to(torch.float64)
        if q.ndim == 0 or q.shape[-1] != self.n_joints:
            raise UserInputError(
                f"{self!r}: q must have shape (..., {self.n_joints}), got {tuple(q.shape)}."
            )
        batch = q.shape[:-1]
        flat = q.reshape(-1, self.n_joints)  # (B, D): the FK kernels want one batch axis
        links, off, _ = self._consts(flat)
        if isinstance(self.robot, Planar2Link):
            origins = self.robot.link_positions(flat)[:, :2, :]  # (B, 2, 2) base, elbow
            angles = torch.stack([flat[:, 0], flat[:, 0] + flat[:, 1]], dim=-1)  # (B, 2)
            a = angles[:, links]  # (B, P)
            c, s = torch.cos(a), torch.sin(a)
            ox, oy = off[:, 0], off[:, 1]  # (P,)
            x = origins[:, links, 0] + c * ox - s * oy
            y = origins[:, links, 1] + s * ox + c * oy
            out = torch.stack([x, y], dim=-1)  # (B, P, 2)
        else:
            cols = self.robot.kernel.frames_transposed(flat)  # (L, 4, 3, B) [R | t]^T
            L, B = cols.shape[0], flat.shape[0]
            # c_p = [R | t]_{link_p} (offset_p, 1) for all spheres as one GEMM with the
            # (L*4, P) matrix holding (offset_p, 1) in link_p's rows; much faster than a
            # gather followed by P batched 3x3 products
            out = self._placement(flat, L).T @ cols.reshape(L * 4, 3 * B)  # (P, 3*B)
            out = out.reshape(-1, 3, B).permute(2, 0, 1)  # (B, P, 3)
        return out.reshape(*batch, len(self), self.dim)

    def reach_bounds(self, margin: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
        """Axis-aligned box around the base that holds every sphere in every configuration.

        A sphere is at most (summed lengths of the joint offsets from the base to its
        link's origin) + |offset| + radius from the base origin. Use it to size a
        grid distance field for joint-space optimisation, where the elbow may be far from
        the demonstrated end-effector path.

        Args:
            margin: added on every side [m], >= 0.

        Returns:
            lower, upper: (dim,) float64 [m], centred on the base origin.
        """
        if isinstance(self.robot, Planar2Link):
            to_origin = [0.0, self.robot.l1]  # base -> link frame origin, per link
        else:
            lengths = [math.sqrt(sum(v * v for v in j.xyz)) for j in self.robot.joints]
            to_origin = [sum(lengths[:k]) for k in range(len(lengths) + 1)]
        to_origin = torch.tensor(to_origin, dtype=torch.float64)[self.links]  # (P,)
        far = to_origin + self.offsets.norm(dim=-1) + self.radii  # (P,)
        extent = float(far.max()) + float(margin)
        half = torch.full((self.dim,), extent, dtype=torch.float64)
        return -half, half

    # ------------------------------------------------------------ self-collision

    def self_collision_pairs(
        self, min_link_gap: int = 2, q_ref: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Sphere pairs to check for self-collision.

        A pair (i, j) is kept when its links are at least `min_link_gap` apart along the
        chain (adjacent links always touch at their joint), is not in the spec's
        ``self_collision.ignore`` list, and its spheres do not already overlap at the
        reference configuration `q_ref` (pairs that overlap there are modelling artefacts
        of neighbouring links, not collisions).

        Args:
            min_link_gap: smallest |link index difference| checked, >= 1.
            q_ref: (D,) reference configuration [rad]; default the middle of the joint
                limits (0 where a joint is unlimited).

        Returns:
            (Q, 2) long sphere indices, i < j.
        """
        if isinstance(min_link_gap, bool) or not isinstance(min_link_gap, int) or min_link_gap < 1:
            raise UserInputError(f"min_link_gap must be an int >= 1, got {min_link_gap!r}.")
        P = len(self)
        ii, jj = torch.triu_indices(P, P, offset=1)
        gap = (self.links[ii] - self.links[jj]).abs()
        keep = gap >= min_link_gap
        ignore = {frozenset((a, b)) for a, b in self.spec.ignore_pairs}
        if ignore:
            names = self.spec.links
            keep &= torch.tensor(
                [
                    frozenset((names[a], names[b])) not in ignore
                    for a, b in zip(ii.tolist(), jj.tolist(), strict=True)
                ],
                dtype=torch.bool,
            )
        lo, hi = self.robot.limits  # on the robot's device
        if q_ref is None:
            lo, hi = lo.to(torch.float64), hi.to(torch.float64)
            finite = torch.isfinite(lo) & torch.isfinite(hi)
            q_ref = torch.where(finite, (lo + hi) / 2, torch.zeros_like(lo))
        q_ref = torch.as_tensor(q_ref, dtype=torch.float64, device=lo.device)
        c = self.centers(q_ref).cpu()  # (P, dim), beside the radii and pair indices
        d = (c[ii] - c[jj]).norm(dim=-1) - self.radii[ii] - self.radii[jj]
        keep &= d > 0
        return torch.stack([ii[keep], jj[keep]], dim=-1)

    def self_distances(self, q: torch.Tensor, pairs: torch.Tensor) -> torch.Tensor:
        """Clearance between the spheres of each pair (negative when they overlap).

        Args:
            q: (..., D) joint angles [rad].
            pairs: (Q, 2) sphere indices, e.g. from `self_collision_pairs`.

        Returns:
            (..., Q) ``|c_i - c_j| - r_i - r_j`` [m].
        """
        c = self.centers(q)  # (..., P, dim)
        r = self.radii_like(c)
        pairs = pairs.to(c.device)
        i, j = pairs[:, 0], pairs[:, 1]
        return (c[..., i, :] - c[..., j, :]).norm(dim=-1) - r[i] - r[j]
