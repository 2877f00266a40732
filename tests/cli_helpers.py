"""Running the real CLI entry point in the test's own process."""

from __future__ import annotations

from pipelines.cli import main

# The options of a tiny `fvrs train` run: one 10-step test episode, 10-step rollouts, no TensorBoard.
TINY_TRAIN_ARGS = (
    "--test-episodes", "1", "--test-steps", "10", "--train.max-rollout-steps", "10", "--no-train.tensorboard",
)  # fmt: skip


def fvrs_in_process(capsys, *args: str) -> tuple[int, str, str]:
    """``fvrs ARGS`` through :func:`pipelines.cli.main` in this process (pool workers are processes
    of their own): its exit code, stdout and stderr (read from pytest's ``capsys``)."""
    try:
        code = main(list(args))
    except SystemExit as e:
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err
