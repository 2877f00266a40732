"""PPO (Schulman et al. 2017) as in the paper's appendix A.3.

A Gaussian policy whose mean is bounded to the action bounds (0.1 tanh(.)) and
whose standard deviation is fixed (0.015), a state-value critic, the clipped
surrogate objective with clip epsilon 0.1. Rollouts are the same random-length
rollouts from the fixed start as DDPG's; once ``steps_per_update`` transitions
have been collected the policy is updated for ``epochs`` passes over them in
minibatches, with generalised advantage estimation (a rollout that ends by
truncation is bootstrapped from the critic's value of its last state).
Everything not fixed by the paper is our documented choice, close to the
implementation the paper used (Barhate's PPO-PyTorch).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import nn

from learning.agents.networks import MLP
from learning.agents.ppo_config import PPOConfig
from learning.config.validation import DivergedError, learning_rate_hint

__all__ = ["PPO", "PPOConfig"]


class PPO:
    """A PPO agent with a bounded-mean, fixed-std Gaussian policy (same interface as :class:`~learning.agents.ddpg.DDPG`)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        act_limit: float,
        config: PPOConfig | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.config = c = config or PPOConfig()
        self.obs_dim, self.act_dim, self.act_limit = obs_dim, act_dim, float(act_limit)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.device = torch.device(c.device)
        self.policy = MLP([obs_dim, *c.hidden, act_dim]).to(self.device)
        self.value = MLP([obs_dim, *c.hidden, 1]).to(self.device)
        self.opt = torch.optim.Adam(
            [
                {"params": list(self.policy.parameters()), "lr": c.actor_lr},
                {"params": list(self.value.parameters()), "lr": c.critic_lr},
            ]
        )
        self.pending: list[dict[str, np.ndarray]] = []
        self.updates = 0

    def _mean(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.policy(obs)) * self.act_limit

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic policy: the Gaussian's mean."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device)
        return self._mean(x).cpu().numpy()

    def explore(self, obs: np.ndarray) -> np.ndarray:
        """A sample of the Gaussian policy (not clipped: its log-probability must match; the env clips)."""
        mean = self.act(obs)
        return (mean + self.rng.normal(0.0, self.config.action_std, size=self.act_dim)).astype(np.float32)

    def observe_rollout(self, rollout: dict[str, np.ndarray]) -> None:
        self.pending.append({k: rollout[k] for k in ("obs", "actions", "rewards", "next_obs", "terminated")})

    def _log_prob(self, mean: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        std = self.config.action_std
        z = (actions - mean) / std
        return (-0.5 * z.pow(2) - math.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)

    def update(self, new_transitions: int) -> dict[str, float]:
        """Update once enough transitions are pending; the policy is unchanged since they were collected."""
        c = self.config
        if sum(len(r["rewards"]) for r in self.pending) < c.steps_per_update:
            return {}
        obs, actions, returns, advantages = self._batch()
        with torch.no_grad():
            logp_old = self._log_prob(self._mean(obs), actions)
        n = len(obs)
        losses = []
        for _ in range(c.epochs):
            perm = torch.from_numpy(self.rng.permutation(n)).to(self.device)
            for start in range(0, n, c.minibatch_size):
                idx = perm[start : start + c.minibatch_size]
                adv = advantages[idx]
                if c.normalize_advantages and len(idx) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                ratio = torch.exp(self._log_prob(self._mean(obs[idx]), actions[idx]) - logp_old[idx])
                policy_loss = -torch.min(ratio * adv, ratio.clamp(1 - c.clip, 1 + c.clip) * adv).mean()
                value_loss = nn.functional.mse_loss(self.value(obs[idx]).squeeze(-1), returns[idx])
                loss = policy_loss + c.value_coef * value_loss
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(
                    [*self.policy.parameters(), *self.value.parameters()], c.max_grad_norm
                )
                self.opt.step()
                losses.append((policy_loss.detach(), value_loss.detach()))
        self.pending = []
        self.updates += 1
        pl, vl = torch.stack([p for p, _ in losses]), torch.stack([v for _, v in losses])
        stats = {"policy_loss": float(pl.mean()), "value_loss": float(vl.mean())}
        self._check_finite(stats, len(losses))
        return stats

    def _check_finite(self, stats: dict[str, float], steps: int) -> None:
        """Raise DivergedError if an update's mean losses ``stats`` (over ``steps`` minibatch steps) or the
        weights it left are not finite: once per update, on numbers already on the CPU."""
        nets = {"policy": self.policy, "value": self.value}
        # A sum per tensor: non-finite if any weight is (or they overflow together, diverged too).
        bad = [
            name
            for name, net in nets.items()
            if not all(math.isfinite(float(p.detach().sum())) for p in net.parameters())
        ]
        losses = {"policy": stats["policy_loss"], "value": stats["value_loss"]}
        if all(math.isfinite(v) for v in losses.values()) and not bad:
            return
        broken = [f"the {name} loss became {v}" for name, v in losses.items() if not math.isfinite(v)]
        what = broken[0] if broken else f"the {bad[0]} network's weights became non-finite"
        raise DivergedError(
            f"{what} at PPO update {self.updates} ({steps} minibatch steps); "
            f"{learning_rate_hint(self.config)}"
        )

    @torch.no_grad()
    def _batch(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        c = self.config
        obs_all, act_all, ret_all, adv_all = [], [], [], []
        for r in self.pending:
            o = torch.as_tensor(r["obs"], device=self.device)
            v = self.value(o).squeeze(-1).cpu().numpy()
            last = torch.as_tensor(r["next_obs"][-1:], device=self.device)
            v_last = 0.0 if r["terminated"][-1] else float(self.value(last).squeeze())
            rewards, term = r["rewards"], r["terminated"]
            adv = np.zeros(len(rewards), dtype=np.float32)
            gae, v_next = 0.0, v_last
            for t in range(len(rewards) - 1, -1, -1):
                nonterminal = 1.0 - term[t]
                delta = rewards[t] + c.gamma * v_next * nonterminal - v[t]
                gae = delta + c.gamma * c.gae_lambda * nonterminal * gae
                adv[t] = gae
                v_next = v[t]
            obs_all.append(r["obs"])
            act_all.append(r["actions"])
            adv_all.append(adv)
            ret_all.append(adv + v)
        to = lambda xs: torch.as_tensor(np.concatenate(xs), dtype=torch.float32, device=self.device)  # noqa: E731
        return to(obs_all), to(act_all), to(ret_all), to(adv_all)

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimiser, RNG and the not-yet-used on-policy rollouts."""
        return {
            "policy": self.policy.state_dict(),
            "value": self.value.state_dict(),
            "opt": self.opt.state_dict(),
            "pending": self.pending,
            "rng": self.rng.bit_generator.state,
            "updates": self.updates,
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.policy.load_state_dict(st["policy"])
        self.value.load_state_dict(st["value"])
        self.opt.load_state_dict(st["opt"])
        self.pending = list(st["pending"])
        self.rng.bit_generator.state = st["rng"]
        self.updates = int(st["updates"])
