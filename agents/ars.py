"""Augmented Random Search with paired episodes: :class:`PairedARS` (issue 11).

ARS (Mania, Guy and Recht 2018, "Simple random search provides a competitive approach
to reinforcement learning", V2-t: normalised observations, the top ``n_top`` of
``n_delta`` directions, the step scaled by the returns' std) searches the weights of a
linear policy directly: per iteration it draws ``n_delta`` directions delta_k, plays the
2 ``n_delta`` candidates theta +- delta_std delta_k and moves theta along
sum_k (R+_k - R-_k) delta_k. sb3-contrib's :class:`sb3_contrib.ARS` plays each candidate
on fresh episodes, one after the other; here every candidate plays THE SAME M episodes
(common random numbers: the same start, reference, field conditions and sensor noise
per episode seed), all 2 ``n_delta`` M of them side by side on one vector env, robot r
acting for candidate r // M on episode r % M. The difference R+_k - R-_k is then a paired
one: on the field tasks the episode-to-episode spread of a return (about +-55 on
TrackingField-v0) is far larger than what one direction changes, and pairing removes
it (the same reason ``docs/benchmark.md`` compares policies on paired episodes).

The episodes of iteration i are drawn from ``numpy.random.default_rng([seed, i])`` in
[:data:`TRAIN_SEED_MIN`, 2**31): disjoint from the benchmark's (0..49), the tuning
(10000..) and the validation seeds (10**6 + j), the same on a resume. Observations are
normalised by the training VecNormalize (``norm_obs=True, norm_reward=False``), updated
by every robot's steps, so all candidates of a step see the same statistics.

The model is an sb3-contrib ARS model (``LinearPolicy``, with or without bias): saved,
loaded and scored like any other (``agents.algos.ALGOS["ars"]``). Imported only when
the ``ars`` algorithm is used (it needs sb3-contrib).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from sb3_contrib import ARS
from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["PairedARS", "TRAIN_SEED_MIN", "episode_seeds"]

#: the training episodes' seeds are drawn from [TRAIN_SEED_MIN, 2**31)
TRAIN_SEED_MIN = 3 * 10**6


def episode_seeds(seed: int, iteration: int, m: int) -> list[int]:
    """The M episode seeds every candidate of ``iteration`` plays (run ``seed``)."""
    rng = np.random.default_rng([int(seed), int(iteration)])
    return rng.integers(TRAIN_SEED_MIN, 2**31, size=m).tolist()


class PairedARS(ARS):
    """:class:`sb3_contrib.ARS` whose candidates play the same episodes side by side.

    The env must be a VecEnv of ``2 n_delta M`` envs (M >= 1 episodes per candidate) whose
    ``reset`` honours per-env seeds (``owmr_gym.sb3.OWMRVecEnv`` or SB3's
    ``DummyVecEnv``), optionally inside a VecNormalize with ``norm_reward=False``; the
    policy ``LinearPolicy``. Other arguments: :class:`sb3_contrib.ARS` (``async_eval``
    is not supported: the candidates already run batched). ``num_timesteps`` counts
    every robot-step played, the ones after a robot's episode ended included.
    """

    _stopped = False  #: a callback asked to stop (learn() returns after this iteration)
    _pending: Any = None  #: the callback of an iteration's last step, run after the update

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_stopped", "_pending"]

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.env is not None:
            self._check_layout()

    def _check_layout(self) -> None:
        n = self.n_envs
        if n % self.pop_size:
            raise ValueError(
                f"PairedARS plays every candidate on the same M episodes side by side: n_envs "
                f"must be a multiple of 2 n_delta = {self.pop_size}, got {n}"
            )
        shapes = [tuple(p.shape) for p in self.policy.parameters()]
        A, D = self._dims()
        if shapes not in ([(A, D)], [(A, D), (A,)]):
            raise ValueError(
                f"PairedARS batches linear policies only (policy 'LinearPolicy'); this policy's "
                f"parameters have shapes {shapes}"
            )
        if getattr(self.policy, "squash_output", False):
            raise ValueError(
                "PairedARS searches the linear output itself (clipped to the action space); "
                "a squashed (tanh) policy would act otherwise than searched: use "
                "squash_output=False"
            )
        vn = self._vec_normalize_env  # also inside a VecFrameStack
        if vn is not None and vn.norm_reward:
            raise ValueError(
                "PairedARS ranks candidates by their true returns: use "
                "normalize: {'norm_obs': True, 'norm_reward': False}"
            )
        if self.alive_bonus_offset != 0 or self.n_eval_episodes != 1:
            raise ValueError(
                "PairedARS plays one episode per env (M = n_envs / (2 n_delta) per candidate) "
                "and adds no alive bonus: leave n_eval_episodes=1 and alive_bonus_offset=0, got "
                f"{self.n_eval_episodes} and {self.alive_bonus_offset}"
            )

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True,
                       device: Any = "auto") -> None:  # fmt: skip
        """Also the search's centre theta from the loaded policy (sb3-contrib's ARS leaves
        ``weights`` at the zeros of ``_setup_model`` after ``load``: a resumed search
        would restart from zero)."""
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)
        self.weights = th.nn.utils.parameters_to_vector(self.policy.parameters()).detach()

    def _dims(self) -> tuple[int, int]:
        """(A, D): the action and observation sizes of the linear policy."""
        return int(np.prod(self.action_space.shape)), int(np.prod(self.observation_space.shape))

    def _split(self, cand: th.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """(W (P, A, D), b (P, A)) of the candidates' parameter vectors (P, n_params), in
        the order of ``parameters_to_vector`` (weight row-major, then bias)."""
        A, D = self._dims()
        c = cand.detach().cpu().numpy().astype(np.float32)
        W = c[:, : A * D].reshape(-1, A, D)
        b = c[:, A * D :] if c.shape[1] > A * D else np.zeros((len(c), A), np.float32)
        return W, b

    def evaluate_candidates(
        self, candidate_weights: th.Tensor, callback: BaseCallback, async_eval: Any
    ) -> th.Tensor:
        """The mean return of each candidate (P,) over the iteration's M episodes."""
        if async_eval is not None:
            raise ValueError("PairedARS runs its candidates batched; async_eval is not supported")
        P, venv = self.pop_size, self.env
        N = venv.num_envs
        M = N // P
        seeds = episode_seeds(self.seed or 0, self._n_updates, M)
        venv.unwrapped._seeds = [seeds[r % M] for r in range(N)]  # VecEnv.seed() gives seed + i
        W, b = self._split(candidate_weights)
        low, high = self.action_space.low, self.action_space.high
        self.ep_info_buffer = []
        callback.on_rollout_start()
        obs = venv.reset()
        done = np.zeros(N, dtype=bool)
        ret = np.zeros(N)
        length = np.zeros(N, dtype=np.int64)
        norm = self._vec_normalize_env  # (true rewards: norm_reward is off, checked)
        while not done.all():
            o = np.asarray(obs, dtype=np.float32).reshape(P, M, -1)
            a = np.einsum("pad,pmd->pma", W, o) + b[:, None, :]  # robot r: candidate r // M
            a = np.clip(a.reshape(N, -1), low, high)
            obs, rew, dones, _infos = venv.step(a)
            raw = norm.get_original_reward() if norm is not None else rew
            live = ~done
            ret[live] += raw[live]
            length[live] += 1
            done |= dones
            self.num_timesteps += N
            if done.all():  # the last step's callback runs after the update (_do_one_update)
                self._pending = callback
            elif not callback.on_step():
                self._stopped = True
                break
        callback.on_rollout_end()
        if self.ep_success_buffer is not None:  # inside learn(): the episode log
            self._mimic_monitor_wrapper(ret[done], length[done])
        return th.as_tensor(ret.reshape(P, M).mean(axis=1), dtype=th.float32)

    def _do_one_update(self, callback: BaseCallback, async_eval: Any) -> None:
        """One iteration. The callbacks of its last env step run after the update, so a
        checkpoint or an evaluation there holds the new theta and update count (a resume
        then starts the next iteration); an iteration a callback stops (a SIGINT) leaves
        theta and the count alone (a resume replays it)."""
        if self._stopped:
            return
        before = self.weights.clone()
        self._pending = None
        super()._do_one_update(callback, async_eval)
        if self._stopped:
            self.weights = before
            self.policy.load_from_vector(before.cpu())
            self._n_updates -= 1
        elif self._pending is not None:
            self._pending = None
            if not callback.on_step():
                self._stopped = True

    def learn(self, total_timesteps: int, callback: Any = None, log_interval: int = 1,
              tb_log_name: str = "ARS", reset_num_timesteps: bool = True,
              async_eval: Any = None, progress_bar: bool = False) -> PairedARS:  # fmt: skip
        """:meth:`sb3_contrib.ARS.learn`, ending at a callback's False (e.g. a SIGINT)."""
        self._stopped = False
        total, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total and not self._stopped:
            self._update_current_progress_remaining(self.num_timesteps, total)
            self._do_one_update(callback, async_eval)
            if log_interval is not None and self._n_updates % log_interval == 0:
                self.dump_logs()
        callback.on_training_end()
        return self
