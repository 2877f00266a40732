"""Runs: one agent's training loop, the evaluation protocol, A agents per strategy on a pool or Ray, run directories."""
