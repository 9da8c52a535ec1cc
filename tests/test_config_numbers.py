"""Every config dataclass stores numpy scalars as Python numbers and refuses
bools in number fields (mjx_loco.config_numbers). No compilation here."""

import dataclasses

import numpy as np
import pytest

from mjx_loco import env, heightfield, lidar, networks, pmtg, ppo, robot, scenes, terrain, train
from mjx_loco.config_numbers import store_python_numbers


def _train_config(**kw):
  p = ppo.PPOConfig()
  base = dict(env=env.EnvConfig(), net=networks.NetworkConfig(), ppo=p,
              num_timesteps=p.steps_per_iteration)
  base.update(kw)
  return train.TrainConfig(**base)


# (name, factory taking field overrides): every frozen config that validates
# its own fields. Bounds has no defaults, so its factory supplies them.
CONFIGS = [
    ("Bounds", lambda **kw: terrain.Bounds(**{"lo": 0.5, "hi": 1.0, **kw})),
    ("GridConfig", heightfield.GridConfig),
    ("TerrainConfig", terrain.TerrainConfig),
    ("PhysicsConfig", robot.PhysicsConfig),
    ("PMTGConfig", pmtg.PMTGConfig),
    ("LidarConfig", lidar.LidarConfig),
    ("RewardConfig", env.RewardConfig),
    ("CurriculumConfig", env.CurriculumConfig),
    ("EnvConfig", env.EnvConfig),
    ("NetworkConfig", networks.NetworkConfig),
    ("PPOConfig", ppo.PPOConfig),
    ("TrainConfig", _train_config),
    ("MazeConfig", scenes.MazeConfig),
    ("MountainConfig", scenes.MountainConfig),
    ("OfficeConfig", scenes.OfficeConfig),
    ("PeopleConfig", scenes.PeopleConfig),
    ("ForestConfig", scenes.ForestConfig),
    ("CliffConfig", scenes.CliffConfig),
    ("ContinuousConfig", scenes.ContinuousConfig),
]


def _is_number(v):
  return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number_fields(cfg):
  """(field, value) of the scalar number fields and the tuples of numbers,
  as the default config holds them."""
  out = []
  for f in dataclasses.fields(cfg):
    v = getattr(cfg, f.name)
    if _is_number(v) or (isinstance(v, tuple) and v and all(_is_number(x) for x in v)):
      out.append((f.name, v))
  return out


def _numpy(v):
  # float64 keeps every default exact (GridConfig's whole-multiple check has
  # a 1e-6 tolerance); it is still a numpy scalar to convert.
  if isinstance(v, tuple):
    return tuple(_numpy(x) for x in v)
  return np.int64(v) if isinstance(v, int) else np.float64(v)


@pytest.mark.parametrize("name,make", CONFIGS, ids=[n for n, _ in CONFIGS])
def test_numpy_scalars_are_stored_as_python_numbers(name, make):
  fields = _number_fields(make())
  assert fields, f"{name} has no number field to test"
  for field, value in fields:
    cfg = make(**{field: _numpy(value)})
    got = getattr(cfg, field)
    assert got == value, (name, field)
    if isinstance(value, tuple):
      assert all(type(g) is type(v) for g, v in zip(got, value)), (name, field, got)
    else:
      assert type(got) is type(value), (name, field, type(got))


@pytest.mark.parametrize("name,make", CONFIGS, ids=[n for n, _ in CONFIGS])
def test_bools_in_number_fields_are_refused_by_name(name, make):
  for field, value in _number_fields(make()):
    bad = (True,) * len(value) if isinstance(value, tuple) else np.bool_(True)
    with pytest.raises(ValueError, match=rf"^{field}=.*not (a bool|bools)"):
      make(**{field: bad})


def test_float32_values_pass_the_range_checks():
  # np.float32 is no Python float: before config_numbers these were refused
  # by PhysicsConfig and PMTGConfig's isinstance checks.
  phys = robot.PhysicsConfig(kp=np.float32(200.0), physics_dt=np.float32(0.002),
                             action_repeat=np.int32(5))
  assert (phys.kp, phys.action_repeat) == (200.0, 5) and type(phys.physics_dt) is float
  assert phys.physics_dt == pytest.approx(0.002)
  tg = pmtg.PMTGConfig(frequency_range=tuple(np.float32([1.5, 3.0])), steering=np.float32(0.5))
  assert tg.frequency_range == (1.5, 3.0) and type(tg.frequency_range[0]) is float
  assert tg.steering == 0.5 and type(tg.steering) is float
  # Equal configs from either kind of number hash alike (static jit arguments).
  assert hash(robot.PhysicsConfig(kp=np.float32(200.0))) == hash(robot.PhysicsConfig(kp=200.0))


def test_float_fields_store_numpy_integers_as_floats():
  grid = heightfield.GridConfig(size_x=np.int64(6), size_y=np.int64(6))
  assert type(grid.size_x) is float and grid.size_x == 6.0
  # A Python int in a float field is left alone (an int is a valid float).
  assert type(heightfield.GridConfig(size_x=6).size_x) is int


def test_arrays_strings_and_nested_configs_are_left_alone():
  @dataclasses.dataclass(frozen=True)
  class Holder:
    name: str = "x"
    table: object = None
    nested: object = None

    def __post_init__(self):
      store_python_numbers(self)

  table = np.arange(3.0)
  nested = terrain.Bounds(0.1, 0.2)
  h = Holder(table=table, nested=nested)
  assert h.table is table and h.nested is nested and h.name == "x"
  # TrainConfig's recipe is (flag, value) pairs: its bools are flags' values,
  # kept; its numpy numbers are stored as Python ones.
  cfg = _train_config(recipe=(("random_initial_phase", True), ("steering", np.float32(0.5))))
  assert cfg.recipe == (("random_initial_phase", True), ("steering", 0.5))
  assert type(cfg.recipe[1][1]) is float
  # A bool field keeps its bool; a numpy bool becomes Python's.
  assert type(env.CurriculumConfig(enabled=np.bool_(False)).enabled) is bool
