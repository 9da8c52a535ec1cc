"""A tiny Brax-API navigation env with the project's dict observations.

Fast to compile, so the PPO loop's mechanics (resume, device split) are tested
without MJX; the real environment is exercised in tests/test_train.py.
"""

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State


class PointNav(Env):
  """A point pushed by its 2-D action towards a target; reward = approach speed."""

  def __init__(self, dt=0.1):
    self.dt = dt

  def reset(self, rng):
    k1, k2 = jax.random.split(rng)
    pos = jax.random.uniform(k1, (2,), minval=-1, maxval=1)
    target = jax.random.uniform(k2, (2,), minval=-1, maxval=1)
    info = {"pos": pos, "target": target, "task_key": rng}
    return State(pipeline_state=None, obs=self._obs(pos, target), reward=jnp.zeros(()),
                 done=jnp.zeros(()), metrics={"dist": jnp.linalg.norm(target - pos)}, info=info)

  def step(self, state, action):
    pos, target = state.info["pos"], state.info["target"]
    new = pos + self.dt * jnp.clip(action, -1, 1)
    d0, d1 = jnp.linalg.norm(target - pos), jnp.linalg.norm(target - new)
    info = dict(state.info, pos=new)
    return state.replace(obs=self._obs(new, target), reward=(d0 - d1) / self.dt,
                         done=(d1 < 0.05).astype(jnp.float32), metrics={"dist": d1}, info=info)

  def _obs(self, pos, target):
    rel = target - pos
    return {"lidar": jnp.tile(jnp.linalg.norm(rel)[None], 4), "proprio": pos,
            "target": rel}

  @property
  def observation_size(self):
    return {"lidar": (4,), "proprio": (2,), "target": (2,)}

  @property
  def action_size(self):
    return 2

  @property
  def backend(self):
    return "toy"
