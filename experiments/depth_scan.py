"""Write a synthetic depth-camera scan of a scene preset's obstacles (a point cloud).

    python experiments/depth_scan.py conf/scene/pick_place_d.yaml scan_d.ply
    python experiments/optimize.py scene=from_point_cloud scene.path=scan_d.ply

The camera and its noise model: torch_demoopt/scene/depth_camera.py (`synthetic_scan`,
`DEFAULT_CAMERA`). The cloud is written atomically as .ply, .npy or .pcd
(`torch_demoopt.scene.point_cloud.save_point_cloud`). A bad preset or output path prints
one line ``error: ...`` and exits with code 2, as the other entry points.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from torch_demoopt.cli import run_guarded


def scan(argv: Sequence[str] | None = None) -> dict:
    """Parse the arguments, scan, write; returns what was written."""
    from omegaconf import OmegaConf

    from torch_demoopt.errors import UserInputError
    from torch_demoopt.scene.depth_camera import DEFAULT_CAMERA, PinholeCamera, synthetic_scan
    from torch_demoopt.scene.point_cloud import save_point_cloud
    from torch_demoopt.scene.primitives import primitive_from_dict

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "scene",
        help="scene preset yaml with an `obstacles` list (e.g. conf/scene/pick_place_d.yaml)",
    )
    ap.add_argument("out", help="output point cloud (.ply, .npy or .pcd)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the depth noise")
    ap.add_argument("--width", type=int, default=DEFAULT_CAMERA.width)
    ap.add_argument("--height", type=int, default=DEFAULT_CAMERA.height)
    args = ap.parse_args(argv)
    preset = Path(args.scene).expanduser()
    if not preset.is_file():
        raise UserInputError(
            f"{preset}: scene preset not found; give a yaml such as conf/scene/pick_place_d.yaml."
        )
    cfg = OmegaConf.load(preset)
    obstacles = cfg.get("obstacles") if hasattr(cfg, "get") else None
    if not obstacles:
        raise UserInputError(
            f"{preset}: no `obstacles` list; a scene preset lists its primitives under "
            "`obstacles:` (see conf/scene/pick_place_d.yaml)."
        )
    prims = [primitive_from_dict(d, 3, index=i) for i, d in enumerate(obstacles)]
    cam = PinholeCamera(width=args.width, height=args.height)
    pts = synthetic_scan(prims, cam, torch.Generator().manual_seed(args.seed))
    out = save_point_cloud(Path(args.out).expanduser(), pts)
    print(f"{out}: {len(pts)} points of {len(prims)} obstacles")
    return {"path": str(out), "points": len(pts), "obstacles": len(prims)}


def main(argv: Sequence[str] | None = None) -> dict:
    out = Path(argv[1] if argv and len(argv) > 1 else ".")
    return run_guarded(lambda: scan(argv), out.parent, ())


if __name__ == "__main__":
    main(sys.argv[1:])
