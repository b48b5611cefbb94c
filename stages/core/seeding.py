"""Deterministic seeds: one root seed, stable per-sample seeds derived by hashing keys.

``derive_seed(seed, "faucet", "train", 17)`` is the same on every run, process and machine
(Python's ``hash()`` is salted per process and is never used), so work split across workers or
shards gives the same samples as a single process.
"""

from __future__ import annotations

import hashlib
import random

import numpy as np


def derive_seed(*keys: object) -> int:
    """A 63-bit seed from the text of ``keys``."""
    text = "\x1f".join(repr(k) if not isinstance(k, str) else k for k in keys)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


def rng_for(*keys: object) -> np.random.Generator:
    """A numpy Generator seeded by :func:`derive_seed` of ``keys``."""
    return np.random.default_rng(derive_seed(*keys))


def seed_everything(seed: int) -> None:
    """Seed Python, numpy's legacy global generator and torch (when installed)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    try:
        import torch
    except ImportError:
        return
    torch.manual_seed(seed)
