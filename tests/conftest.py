"""Test set-up shared by the whole suite.

Two torch threads collapse (~30x slower) when the other core is busy, so every test runs
with one thread.
"""

import matplotlib
import torch

matplotlib.use("Agg")
torch.set_num_threads(1)

