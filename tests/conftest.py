"""Shared pytest set-up: one thread per library, so the suite behaves the same on 2 cores as on 64."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")


def pytest_collection_modifyitems(config, items):
    """Under ``--dist worksteal`` (the Makefile's) the tests marked slow first (a stable sort, the same on
    every xdist worker): the long ones start early and the short ones fill the workers' last minutes,
    instead of one long test running alone at the end. Not under xdist's default scheduling, which
    hands each worker a fixed first chunk of the order and so would give one worker every slow test."""
    if config.getoption("dist", default="no") == "worksteal":
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)
