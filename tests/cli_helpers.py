"""Running experiments/optimize.py in a subprocess (`run_cli`) or its job in this process
(`run_job`), and composing its config in process, shared by the CLI tests."""

import contextlib
import io
import logging
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "experiments" / "optimize.py"

# a letter job small enough for a test (~3-4 s, most of it imports)
TINY_LETTER = [
    "task=letter",
    "scene=letter_default",
    "task.points=15",
    "optimizer.iterations=3",
    "optimizer.samples=40",
    "window.size=5",
    "scene.grid_resolution=64",
    "logger.progress=false",
]


def run_cli(args, cwd=REPO, script=SCRIPT, timeout=300):
    """Run the entry point with a clean, single-threaded environment."""
    env = {
        k: v for k, v in os.environ.items() if k not in ("TORCH_DEMOOPT_DEBUG", "HYDRA_FULL_ERROR")
    }
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    return subprocess.run(
        [sys.executable, str(script), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


# a pick-and-place job small enough for a test
TINY_PICK = [
    "task=pick_place",
    "optimizer.iterations=2",
    "optimizer.samples=40",
    "scene.grid_resolution=32",
    "logger.progress=false",
]


def compose(overrides):
    """The entry point's config (conf/config.yaml + `overrides`) as a `Config` object."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    from torch_demoopt.config import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return OmegaConf.to_object(hydra_compose("config", overrides=overrides))


@contextlib.contextmanager
def _chdir(path):
    old = os.getcwd()
    os.chdir(path or old)
    try:
        yield
    finally:
        os.chdir(old)


def run_job(args, cwd=None, online=False):
    """experiments/optimize.py's job (`torch_demoopt.run`) in this process, guarded as the
    entry point guards it (`cli.run_guarded`: one ``error: ...`` line on stderr, exit code
    2 or 3): a `subprocess.CompletedProcess` like `run_cli`'s, without the 3-4 s of a new
    interpreter. stdout holds the log lines of the job (INFO and above).

    Args:
        args: overrides as for `run_cli`; ``hydra.run.dir=<dir>`` names the run directory
            (default: ``<cwd>/run``). Other ``hydra.*`` overrides and ``-m`` need Hydra's
            launcher: use `run_cli` for those.
        cwd: the working directory of the job (default: unchanged).
        online: experiments/online.py's job (`torch_demoopt.run_online`) instead.
    """
    from torch_demoopt.cli import run_guarded
    from torch_demoopt.pipeline import compose, run, run_online

    if online:
        job, name, complete = run_online, "online", ("metrics.json",)
    else:
        job, name, complete = run, "config", ("result.pt", "metrics.json")

    overrides, run_dir = [], None
    for a in args:
        if a.startswith("hydra.run.dir="):
            run_dir = Path(a.split("=", 1)[1])
        elif a.startswith(("hydra.", "-")):
            raise ValueError(f"run_job cannot take {a!r}; use run_cli")
        else:
            overrides.append(a)
    if run_dir is None:
        run_dir = Path(cwd or ".") / "run"
    out, err = io.StringIO(), io.StringIO()
    handler = logging.StreamHandler(out)
    handler.setFormatter(logging.Formatter("[%(name)s][%(levelname)s] - %(message)s"))
    root = logging.getLogger()
    level = root.level
    root.addHandler(handler)
    root.setLevel(logging.INFO)
    code = 0
    try:
        with _chdir(cwd), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            run_guarded(
                lambda: job(compose(*overrides, config_name=name), run_dir).metrics,
                run_dir,
                complete,
            )
    except SystemExit as e:
        code = e.code
    finally:
        root.removeHandler(handler)
        root.setLevel(level)
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())
