"""Small Gymnasium wrappers for the PPO training loop."""

from __future__ import annotations

import gymnasium as gym


class FinalInfoOnly(gym.Wrapper):
    """Passes ``info`` on only at the step that ends an episode; at reset and on every other step it is ``{}``.

    A Gymnasium vector env copies every key of every sub-env's info into per-key arrays at every step
    (``VectorEnv._add_info``, a third of a Lunar Lander vector step with our ~10 info keys), and in worker
    processes pickles them back; the training loop reads infos only from ``final_info``, which this wrapper
    leaves whole. Wrap it outermost (after ``CommWrapper``, which reads the inner env's reset info), and only
    around training envs: evaluation reads the info of every step.
    """

    def reset(self, *, seed=None, options=None):
        obs, _ = self.env.reset(seed=seed, options=options)
        return obs, {}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, info if terminated or truncated else {}
