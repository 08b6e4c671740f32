"""Torch set-up shared by training and loading.

Imported lazily, so ``owmr --help`` stays torch-free.
"""

from __future__ import annotations

import os

__all__ = ["setup_torch", "TORCH_THREADS"]

#: one intra-op thread: reproducible and fastest for small MLPs on a shared 2-core machine
TORCH_THREADS = int(os.environ.get("OWMR_TORCH_THREADS", "1"))


def setup_torch() -> None:
    """Import torch and fix its thread counts (idempotent)."""
    import torch

    if torch.get_num_threads() != TORCH_THREADS:
        torch.set_num_threads(TORCH_THREADS)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # only allowed before the first parallel op; already set
        pass
