"""Shared pytest set-up: one thread per library, so the suite behaves the same on 2 cores as on 64."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
