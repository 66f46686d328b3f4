"""Write a collision-sphere YAML for a URDF arm (or the planar 2-link arm).

Spheres are placed along each link's segment between consecutive joint origins
(`torch_demoopt.robots.spheres.fit_spheres`); the end-effector origin always gets one.

Examples::

    python tools/fit_spheres.py path/arm.urdf --ee-link tool0 --radius 0.07 -o arm_spheres.yaml
    python tools/fit_spheres.py path/arm.urdf --ee-link tool0 --radius 0.06 \\
        --link-radius link_1=0.09 --link-radius link_2=0.08 --spacing 0.05 -o spheres.yaml
    python tools/fit_spheres.py planar --l1 1.0 --l2 0.8 --radius 0.05 -o planar.yaml

Check the result (number of spheres, radii) against the real link geometry: the spheres
follow the kinematic skeleton, not meshes, so offset housings are not covered.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from torch_demoopt.errors import UserInputError
from torch_demoopt.robots import KinematicChain, Planar2Link
from torch_demoopt.robots.spheres import RobotSpheres, SphereSpec, fit_spheres, save_sphere_spec


def _parse_link_radius(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep or not name:
                raise ValueError
            out[name] = float(value)
        except ValueError:
            raise UserInputError(
                f"--link-radius {item!r} must look like LINK=RADIUS, e.g. link_1=0.08."
            ) from None
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("urdf", help="URDF file, or the word 'planar' for the planar 2-link arm")
    ap.add_argument("--ee-link", help="end-effector link of the URDF chain")
    ap.add_argument("--radius", type=float, required=True, help="default sphere radius [m]")
    ap.add_argument(
        "--link-radius",
        action="append",
        default=[],
        metavar="LINK=R",
        help="radius of one link [m]; repeat for several links",
    )
    ap.add_argument(
        "--spacing",
        type=float,
        default=None,
        help="max distance between sphere centres on a link [m] (default: radius)",
    )
    ap.add_argument(
        "--links", nargs="+", default=None, help="links to cover (default: all but the root link)"
    )
    ap.add_argument(
        "--ignore",
        nargs=2,
        action="append",
        default=[],
        metavar=("A", "B"),
        help="link pair to leave out of self-collision checks; repeatable",
    )
    ap.add_argument("--l1", type=float, default=1.0, help="planar: first link length [m]")
    ap.add_argument("--l2", type=float, default=1.0, help="planar: second link length [m]")
    ap.add_argument("-o", "--output", required=True, help="YAML file to write")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    try:
        if args.urdf == "planar":
            robot = Planar2Link(args.l1, args.l2)
            what = f"planar 2-link arm l1={args.l1} l2={args.l2}"
        else:
            if not args.ee_link:
                raise UserInputError("--ee-link is required for a URDF (e.g. --ee-link tool0).")
            robot = KinematicChain.from_urdf(args.urdf, args.ee_link)
            what = f"{args.urdf} (root {robot.link_names[0]} -> {args.ee_link})"
        per_link = _parse_link_radius(args.link_radius)
        names = robot.link_names if isinstance(robot, KinematicChain) else ["link1", "link2"]
        unknown = [n for n in per_link if n not in names]
        if unknown:
            raise UserInputError(f"--link-radius names unknown link(s) {unknown}; links: {names}.")
        links = args.links
        if per_link:
            use = links or (names[1:] if isinstance(robot, KinematicChain) else names)
            radius = {n: per_link.get(n, args.radius) for n in use}
        else:
            radius = args.radius
        spec = fit_spheres(robot, radius, spacing=args.spacing, links=links)
        spec = SphereSpec(
            spec.links,
            spec.offsets,
            spec.radii,
            tuple((a, b) for a, b in args.ignore),
            str(args.output),
        )
        RobotSpheres(robot, spec)  # validates links of the ignore pairs too
    except UserInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    header = (
        f"Collision spheres for {what}\n"
        f"written by tools/fit_spheres.py: radius {args.radius} m"
        + (f", per link {per_link}" if per_link else "")
        + f", spacing {args.spacing if args.spacing is not None else 'radius'}\n"
        "offset: centre in the link frame [m]; radius [m]"
    )
    save_sphere_spec(spec, args.output, header)
    counts: dict[str, int] = {}
    for n in spec.links:
        counts[n] = counts.get(n, 0) + 1
    print(
        f"wrote {len(spec)} spheres to {Path(args.output)}: "
        + ", ".join(f"{n} x{c}" for n, c in counts.items())
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
