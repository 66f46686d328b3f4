"""The toolkit's pipeline as functions: `compose` a configuration from the presets in
``conf/`` and overrides, `run` it (in a notebook, a benchmark, or the Hydra entry point
experiments/optimize.py, which is a thin shim around it), `run_online` for the moving-
obstacle demo (experiments/online.py).
"""

from torch_demoopt.pipeline.configs import compose
from torch_demoopt.pipeline.job import RunOutput, run
from torch_demoopt.pipeline.online import OnlineOutput, run_online

__all__ = ["OnlineOutput", "RunOutput", "compose", "run", "run_online"]
