"""Test set-up shared by the whole suite.

Two torch threads collapse (~30x slower) when the other core is busy, so every test runs
with one thread.
"""

import matplotlib
import torch

matplotlib.use("Agg")
torch.set_num_threads(1)


def pytest_collection_modifyitems(config, items):
    """Files with slow (end-to-end) tests first, in their order, then the rest: `make test`
    hands whole files to its two workers (``--dist loadfile``), and a long file picked up
    last runs alone at the end (longest jobs first balances the two)."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow)  # stable: order kept within each part
