"""Execute the notebooks of notebooks/ and write the executed copies, pictures included, to
docs/notebooks/ (`make notebooks`), so a reader sees them without running anything.

    .venv/bin/python tools/execute_notebooks.py                 # every notebook, full settings
    .venv/bin/python tools/execute_notebooks.py 03_kuka_joint_space --tiny

The sources in notebooks/ stay without outputs (tests/test_notebooks.py checks that, and
that each runs); the copies are regenerated whole, each written only after its notebook ran
without an error. ``--tiny`` runs the tests' tiny settings (TORCH_DEMOOPT_NB_TINY=1).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ROOT / "notebooks"
OUT = ROOT / "docs" / "notebooks"


def execute(path: Path, out_dir: Path, tiny: bool = False, timeout: int = 1200) -> Path:
    """Run one notebook in a fresh python3 kernel from the repository root; write its
    executed copy to `out_dir` (atomically). Raises nbclient's CellExecutionError."""
    import nbformat
    from nbclient import NotebookClient

    env = {
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "MPLBACKEND": "module://matplotlib_inline.backend_inline",
    }
    if tiny:
        env["TORCH_DEMOOPT_NB_TINY"] = "1"
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # the kernel inherits this environment
    try:
        nb = nbformat.read(path, as_version=4)
        NotebookClient(
            nb, kernel_name="python3", timeout=timeout, resources={"metadata": {"path": str(ROOT)}}
        ).execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    problems = cell_problems(nb)
    if problems:  # e.g. a figure that failed to draw: shown as a traceback, not raised
        raise RuntimeError(f"{path.name}: " + "; ".join(problems))
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / path.name
    with tempfile.NamedTemporaryFile("w", dir=out_dir, suffix=".tmp", delete=False) as f:
        nbformat.write(nb, f)
    Path(f.name).chmod(0o644)
    Path(f.name).replace(target)
    return target


def cell_problems(nb) -> list[str]:
    """Cells whose outputs hold an error or a traceback on stderr (a display hook that
    failed, e.g. a figure that could not be drawn, does not raise in the kernel)."""
    found = []
    for i, cell in enumerate(nb.cells):
        for o in cell.get("outputs", []) if cell.cell_type == "code" else []:
            if o.output_type == "error":
                found.append(f"cell {i}: {o.ename}: {o.evalue}")
            elif o.output_type == "stream" and o.name == "stderr" and "Traceback" in o.text:
                found.append(f"cell {i}: a traceback on stderr")
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="notebook names (default: all)")
    parser.add_argument("--tiny", action="store_true", help="the tests' tiny settings")
    parser.add_argument("--out", type=Path, default=OUT, help="folder of the executed copies")
    args = parser.parse_args(argv)
    paths = sorted(SOURCES.glob("*.ipynb"))
    if args.names:
        wanted = {n.removesuffix(".ipynb") for n in args.names}
        unknown = wanted - {p.stem for p in paths}
        if unknown:
            print(f"error: no notebook {sorted(unknown)} in {SOURCES}", file=sys.stderr)
            return 2
        paths = [p for p in paths if p.stem in wanted]
    from nbclient.exceptions import CellExecutionError

    for path in paths:
        try:
            target = execute(path, args.out, args.tiny)
        except CellExecutionError as e:
            print(f"error: {path.name}: a cell failed:\n{e}", file=sys.stderr)
            return 1
        except RuntimeError as e:  # `cell_problems`: nothing written
            print(f"error: {e}", file=sys.stderr)
            return 1
        print(
            f"{path.name} -> {target.relative_to(ROOT) if target.is_relative_to(ROOT) else target}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
