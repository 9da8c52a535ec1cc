"""Offscreen pictures and videos with MuJoCo's renderer (headless: EGL, or OSMesa).

    python -m mjx_loco.render --still out.png
    python -m mjx_loco.render RUN_DIR --scene NAME out.mp4 [--seconds S] [--fps F]
        [--width W --height H] [--seed N] [--strip strip.png [--strip-frames N]]
    python -m mjx_loco.render RUN_DIR --family FAMILY out.gif ...

``--still`` writes an image of the Laikago standing on a procedurally
generated terrain (no policy).

With a RUN_DIR (a training output directory, read by
``mjx_loco.train.load_policy``), one deterministic episode of the trained
policy is rolled out (jitted, one environment: ``record_episode``) on a
held-out scene (``--scene``, ``mjx_loco.scenes.SCENES``, in the evaluation
model variant: dynamic_env's people walk) or a training-family task
(``--family``, ``mjx_loco.terrain.FAMILIES``; default: the run's first
training family), until it ends (success, fall, out of bounds, time limit) or
``--seconds`` have passed, at the run's evaluation physics (``Run.eval_env``:
the paper's 1 kHz for a run trained at ``--physics fast``). The frames are
rendered on the host: the episode's heightfield is uploaded to the renderer
(``mjr_uploadHField``), qpos and the people's mocap poses are set per
frame, a camera tracks the robot and a red sphere on a pole marks the
target. One frame every 1/fps s
from t = 0 to the episode's end, both included.

Outputs: ``.mp4`` (mediapy; needs the ffmpeg program, even width and height),
``.gif`` (Pillow, no ffmpeg; identical consecutive frames are merged by the
GIF writer, keeping the timing) and ``--strip OUT.png``: N frames evenly
spread over the episode, side by side (N * width x height; no ffmpeg).

Scenes on small grids. The scenes' default sizes are for the default 12 x 12
m grid; on a smaller one (the cpu preset's 6 x 6 m) the offices' corridor and
rooms do not fit. ``scene_config_for`` then narrows them (corridor 1.2-1.6
m, rooms 1.8-2.4 m wide) and says so; if the scenes still do not fit, it
raises a ValueError naming the field.

MUJOCO_GL selects the GL backend; it defaults to EGL here.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from typing import Optional, Sequence

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjx_loco import robot  # noqa: E402
from mjx_loco.heightfield import GridConfig, height_at  # noqa: E402

VIDEO_EXTENSIONS = (".mp4", ".gif")
OFFICE_SCENES = ("office_1", "office_2", "dynamic_env")
MAX_SIZE = 4096
MAX_SECONDS = 600.0
MAX_FPS = 240

# ----------------------------------------------------------------------------
# Still image


def showcase_terrain(grid: GridConfig, seed: int) -> np.ndarray:
  """Rugged ground with a flight of steps and a few pillars in view."""
  rng = np.random.default_rng(seed)
  h = rng.uniform(-0.03, 0.03, grid.shape)
  k = np.ones(5) / 5
  for axis in (0, 1):
    h = np.apply_along_axis(lambda v: np.convolve(v, k, mode="same"), axis, h)
  xs, ys = grid.x_coords(), grid.y_coords()
  for i, x0 in enumerate(np.arange(0.8, 2.0, 0.3)):
    h[:, xs >= x0] = 0.08 * (i + 1)
  for _ in range(4):
    cx, cy = rng.uniform(-1.5, 0.3), rng.uniform(-1.5, 1.5)
    h[np.ix_(np.abs(ys - cy) < 0.12, np.abs(xs - cx) < 0.12)] = rng.uniform(0.2, 0.4)
  h[np.ix_(np.abs(ys) < 0.4, np.abs(xs) < 0.5)] = 0.0  # spawn patch
  return h.astype(np.float32)


def settle(model: mujoco.MjModel, data: mujoco.MjData, physics: robot.PhysicsConfig,
           seconds: float = 0.5) -> None:
  for _ in range(int(seconds / physics.control_dt)):
    robot.physics_step_c(model, data, robot.STANDING_POSE, physics)


def render_still(path: str, width: int = 960, height: int = 540, seed: int = 0) -> np.ndarray:
  grid = GridConfig(size_x=6.0, size_y=6.0)
  physics = robot.PhysicsConfig()
  heights = showcase_terrain(grid, seed)
  model = robot.build_model(grid, physics, heights=heights)
  data = mujoco.MjData(model)
  ground = float(height_at(grid, heights, 0.0, 0.0))
  data.qpos[:] = np.asarray(robot.standing_qpos(z=ground + robot.NOMINAL_HEIGHT + 0.02, yaw=0.3))
  mujoco.mj_forward(model, data)
  settle(model, data, physics)
  camera = mujoco.MjvCamera()
  camera.lookat[:] = [0.6, 0.0, 0.25]
  camera.distance = 2.6
  camera.azimuth = 215
  camera.elevation = -22
  renderer = mujoco.Renderer(model, height, width)
  try:
    renderer.update_scene(data, camera)
    image = renderer.render()
  finally:
    renderer.close()
  _write_png(path, image)
  return image


def _write_png(path: str, image: np.ndarray) -> None:
  from PIL import Image
  _make_parent(path)
  Image.fromarray(np.ascontiguousarray(image, np.uint8)).save(path)


def _make_parent(path: str) -> None:
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)


# ----------------------------------------------------------------------------
# Argument checks (before anything is loaded or compiled)


def ffmpeg_available() -> bool:
  """True when mediapy (the ``video`` extra) is installed and finds the
  ffmpeg program (or imageio-ffmpeg ships one)."""
  try:
    import mediapy  # optional: pip install -e ".[video]"
  except ImportError:
    return False
  if mediapy.video_is_available():
    return True
  try:
    import imageio_ffmpeg  # optional
  except ImportError:
    return False
  mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
  return mediapy.video_is_available()


def check_video_args(run_dir: str, out: Optional[str] = None, strip: Optional[str] = None,
                     scene: Optional[str] = None, family: Optional[str] = None,
                     seconds: float = 10.0, fps: int = 30, width: int = 640, height: int = 480,
                     seed: int = 0, strip_frames: int = 6) -> None:
  """ValueError naming the field, its value and the accepted range (nothing compiled)."""
  from mjx_loco import scenes, terrain
  if not isinstance(run_dir, str) or not os.path.isdir(run_dir):
    raise ValueError(f"run_dir={run_dir!r} is invalid: accepted is an existing training "
                     "output directory (with policy/ or checkpoints/)")
  if not any(os.path.isdir(os.path.join(run_dir, d)) for d in ("policy", "checkpoints")):
    raise ValueError(f"run_dir={run_dir!r} is invalid: it holds no policy/ or checkpoints/ "
                     "(accepted: a training output directory)")
  if scene is not None and family is not None:
    raise ValueError(f"scene={scene!r} with family={family!r} is invalid: accepted is one of "
                     "--scene and --family")
  if scene is not None and scene not in scenes.SCENES:
    raise ValueError(f"scene={scene!r} is invalid: accepted values are {scenes.SCENES}")
  if family is not None and family not in terrain.FAMILIES:
    raise ValueError(f"family={family!r} is invalid: accepted values are {terrain.FAMILIES}")
  if not (_real(seconds) and 0 < seconds <= MAX_SECONDS):
    raise ValueError(f"seconds={seconds!r} is invalid: accepted range is (0, {MAX_SECONDS:g}] s")
  for name, v, hi in (("fps", fps, MAX_FPS), ("width", width, MAX_SIZE),
                      ("height", height, MAX_SIZE), ("strip_frames", strip_frames, 64)):
    lo = 16 if name in ("width", "height") else 1
    if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and lo <= v <= hi):
      raise ValueError(f"{name}={v!r} is invalid: accepted range is integers in [{lo}, {hi}]")
  if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
    raise ValueError(f"seed={seed!r} is invalid: accepted range is integers in [0, inf)")
  if out is None and strip is None:
    raise ValueError("out=None is invalid with strip=None: accepted is a video path "
                     f"({', '.join(VIDEO_EXTENSIONS)}) and/or a strip path (.png)")
  if out is not None:
    ext = os.path.splitext(out)[1].lower()
    if ext not in VIDEO_EXTENSIONS:
      raise ValueError(f"out={out!r} is invalid: accepted extensions are {VIDEO_EXTENSIONS}")
    if ext == ".mp4":
      if width % 2 or height % 2:
        raise ValueError(f"width={width}, height={height} is invalid for .mp4: accepted are "
                         "even sizes (H.264 4:2:0)")
      if not ffmpeg_available():
        raise ValueError(f"out={out!r} is invalid here: .mp4 needs mediapy and the ffmpeg "
                         "program, one of them is missing (pip install -e '.[video]' and "
                         "e.g. 'apt-get install ffmpeg', or "
                         "write a .gif or a --strip .png, which need no ffmpeg)")
  if strip is not None and os.path.splitext(strip)[1].lower() != ".png":
    raise ValueError(f"strip={strip!r} is invalid: accepted extension is .png")


def _real(x) -> bool:
  return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) \
      and math.isfinite(float(x))


# ----------------------------------------------------------------------------
# Scenes on the run's grid


def scene_config_for(terrain_cfg):
  """(SceneConfig on the env's terrain, note): the defaults where they fit
  the grid, else the offices narrowed for small grids (module doc)."""
  from mjx_loco import scenes
  from mjx_loco.terrain import Bounds
  try:
    return scenes.SceneConfig(terrain=terrain_cfg), ""
  except ValueError as first:
    office = dataclasses.replace(scenes.OfficeConfig(), corridor_width=Bounds(1.2, 1.6),
                                 room_width=Bounds(1.8, 2.4))
    try:
      cfg = scenes.SceneConfig(terrain=terrain_cfg, office=office)
    except ValueError as e:
      g = terrain_cfg.grid
      raise ValueError(f"the scenes do not fit this run's {g.size_x:g} x {g.size_y:g} m grid "
                       f"(default sizes: {first}; narrowed offices: {e})") from e
    g = terrain_cfg.grid
    return cfg, (f"scene sizes narrowed for the {g.size_x:g} x {g.size_y:g} m grid: office "
                 "corridor 1.2-1.6 m, rooms 1.8-2.4 m wide (defaults do not fit: "
                 f"{first})")


def episode_task(env, scene: Optional[str] = None, family: Optional[str] = None,
                 seed: int = 0):
  """(tasks with a leading axis of 1, label, note) for a scene or a family
  (default: the env's first training family)."""
  import jax
  from mjx_loco import rollout, scenes, terrain
  key = jax.random.PRNGKey(seed)
  if scene is not None:
    scfg, note = scene_config_for(env.config.terrain)
    if scene not in OFFICE_SCENES:
      note = ""  # the narrowed sizes are the offices' only
    tasks = scenes.scene_tasks_jit(jax.random.fold_in(key, scenes.SCENE_ID[scene]), scene, scfg, 1)
    return tasks, scene, note
  if family is None:
    family = terrain.FAMILIES[env.config.terrain.active_families[0]]
  tasks, _ = rollout.evaluation_tasks(env, key, 1, families=[family])
  return tasks, family, ""


def scene_route_length(env, tasks) -> np.ndarray:
  """(1,) metres: a scene task's shortest walkable route, which its time limit
  allows for in the evaluation (``scenes.route_lengths``); the same here."""
  from mjx_loco import scenes
  scfg, _ = scene_config_for(env.config.terrain)
  return scenes.route_lengths(scfg, tasks)


# ----------------------------------------------------------------------------
# The episode (jitted, one environment)

_EPISODE_CACHE: dict = {}
CHUNK_STEPS = 50  # policy steps per compiled chunk (0.5 s at 100 Hz)


def _make_episode(env, policy):
  """(start, chunk): jitted reset of one env on given tasks, and CHUNK_STEPS
  deterministic policy steps of it recording qpos, mocap poses, done and the
  episode metrics. Fixed sizes: one compilation serves every --seconds."""
  import jax
  from mjx_loco import rollout
  from mjx_loco.env import EPISODE_METRICS

  def start(key, tasks, route_length):
    return env.reset_from_tasks(tasks, jax.random.split(key, 1), route_length=route_length)

  def chunk(params, state, key):
    def body(state, k):
      action = rollout.act(policy, params, state.obs, k, True)
      ns = env.step_batch(state, action)
      d = ns.pipeline_state
      out = dict(qpos=d.qpos[0], mocap=d.mocap_pos[0], done=ns.done[0] > 0,
                 metrics={m: ns.metrics[m][0] for m in EPISODE_METRICS})
      return ns, out
    return jax.lax.scan(body, state, jax.random.split(key, CHUNK_STEPS))

  return jax.jit(start), jax.jit(chunk)


def record_episode(env, policy, params, tasks, seed: int = 0, seconds: float = 10.0,
                   route_length=None) -> dict:
  """One deterministic episode of one environment on ``tasks`` (leading axis
  1) until it ends or ``seconds`` pass; ``route_length`` (shape (1,),
  optional): the time limit allows for it, as in the scene evaluation
  (``scene_route_length``). Host arrays: ``qpos`` and ``mocap``
  (steps + 1 rows: the start, then after each policy step), ``steps``,
  ``done``, ``metrics`` (the episode's, where done), ``hfield``, ``target``,
  ``time_limit`` (policy steps), ``dt``. Runs in compiled chunks of ``CHUNK_STEPS`` (compiled once per env
  config and policy, whatever ``seconds``)."""
  import jax
  dt = env.config.control_dt
  num_steps = max(1, int(round(seconds / dt)))
  cache_key = (env.config, policy)
  if cache_key not in _EPISODE_CACHE:
    _EPISODE_CACHE[cache_key] = _make_episode(env, policy)
  start, chunk = _EPISODE_CACHE[cache_key]
  k_start, k_run = jax.random.split(jax.random.PRNGKey(seed))
  route = np.full((1,), np.inf, np.float32) if route_length is None else route_length
  state = start(k_start, tasks, np.asarray(route, np.float32))
  first = jax.device_get(dict(qpos=state.pipeline_state.qpos[0],
                              mocap=state.pipeline_state.mocap_pos[0],
                              hfield=state.info["hfield"][0], target=tasks.target[0],
                              time_limit=state.info["time_limit"][0]))
  parts, done_at, steps, i = [], None, 0, 0
  while steps < num_steps and done_at is None:
    state, out = chunk(params, state, jax.random.fold_in(k_run, i))
    out = jax.device_get(out)
    parts.append(out)
    hits = np.nonzero(np.asarray(out["done"]))[0]
    if hits.size:
      done_at = steps + int(hits[0]) + 1
    steps += CHUNK_STEPS
    i += 1
  cat = lambda name: np.concatenate([np.asarray(p[name]) for p in parts])  # noqa: E731
  steps = min(num_steps, done_at) if done_at is not None else num_steps
  done = done_at is not None and done_at <= num_steps
  metrics = {k: float(np.concatenate([np.asarray(p["metrics"][k]) for p in parts])[steps - 1])
             for k in parts[0]["metrics"]}
  return dict(qpos=np.concatenate([np.asarray(first["qpos"])[None], cat("qpos")[:steps]]),
              mocap=np.concatenate([np.asarray(first["mocap"])[None], cat("mocap")[:steps]]),
              steps=steps, done=done, metrics=metrics if done else {},
              hfield=np.asarray(first["hfield"]), target=np.asarray(first["target"]),
              time_limit=int(first["time_limit"]), dt=dt)


def outcome(episode: dict) -> str:
  if not episode["done"]:
    return "running"
  m = episode["metrics"]
  for name in ("success", "fall", "out_of_bounds", "timeout", "nonfinite"):
    if m.get(name, 0.0) > 0:
      return name
  return "done"


# ----------------------------------------------------------------------------
# Frames (host, offscreen GL)


def frame_indices(steps: int, dt: float, fps: int) -> np.ndarray:
  """Episode rows shown: one frame every 1/fps s from t = 0 to the end, both included."""
  duration = steps * dt
  n = int(math.floor(duration * fps + 1e-6)) + 1
  return np.minimum(np.round(np.arange(n) / fps / dt).astype(int), steps)


def _add_marker(scene: mujoco.MjvScene, geom_type, size, pos, rgba, mat=None) -> None:
  if scene.ngeom >= scene.maxgeom:
    return
  mujoco.mjv_initGeom(scene.geoms[scene.ngeom], geom_type, np.asarray(size, np.float64),
                      np.asarray(pos, np.float64),
                      np.eye(3).reshape(-1) if mat is None else np.asarray(mat).reshape(-1),
                      np.asarray(rgba, np.float32))
  scene.ngeom += 1


def render_episode(env_config, episode: dict, fps: int = 30, width: int = 640,
                   height: int = 480) -> np.ndarray:
  """Frames (n, height, width, 3) uint8 of a recorded episode (module doc)."""
  grid = env_config.grid
  model = robot.build_model(grid, env_config.physics, env_config.model_variant)
  model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
  model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
  # This episode's terrain (MuJoCo hfield data in [0, 1], as the env holds it).
  model.hfield_data[:] = episode["hfield"]
  hid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_HFIELD, "terrain")
  data = mujoco.MjData(model)
  heights = episode["hfield"].reshape(grid.shape) * grid.z_range + grid.z_min
  target = episode["target"]
  idx = frame_indices(episode["steps"], episode["dt"], fps)
  qpos, mocap = episode["qpos"], episode["mocap"]

  start_xy = qpos[0, :2]
  heading = math.degrees(math.atan2(target[1] - start_xy[1], target[0] - start_xy[0]))
  camera = mujoco.MjvCamera()
  camera.type = mujoco.mjtCamera.mjCAMERA_FREE
  camera.azimuth = heading + 35.0   # behind the robot's way, a little to its right
  # Walls, furniture, trees (anything well above the start) would hide the
  # robot from a low camera: look down more steeply there.
  tall = float(heights.max() - height_at(grid, heights, start_xy[0], start_xy[1])) > 0.5
  camera.distance, camera.elevation = (3.2, -60.0) if tall else (2.4, -25.0)
  ground_t = float(height_at(grid, heights, target[0], target[1]))

  renderer = mujoco.Renderer(model, height, width)
  frames = []
  try:
    # Per-episode terrain on the GPU (the context holds the hfield mesh).
    if renderer._gl_context is not None:
      renderer._gl_context.make_current()
    mujoco.mjr_uploadHField(model, renderer._mjr_context, hid)
    look = None
    for i in idx:
      data.qpos[:] = qpos[i]
      if model.nmocap:
        data.mocap_pos[:] = mocap[i]
      mujoco.mj_forward(model, data)
      base = qpos[i, :3]
      look = base.copy() if look is None else look + 0.35 * (base - look)  # smoothed follow
      camera.lookat[:] = [look[0], look[1], look[2] - 0.1]
      renderer.update_scene(data, camera)
      scene = renderer.scene
      _add_marker(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [0.09, 0, 0], target, [0.9, 0.1, 0.1, 1])
      pole = (target[2] - ground_t) / 2
      if pole > 0:
        _add_marker(scene, mujoco.mjtGeom.mjGEOM_CYLINDER, [0.015, pole, 0],
                    [target[0], target[1], ground_t + pole], [0.9, 0.1, 0.1, 1])
      frames.append(renderer.render().copy())
  finally:
    renderer.close()
  return np.stack(frames)


# ----------------------------------------------------------------------------
# Writers


def write_video(path: str, frames: np.ndarray, fps: int) -> None:
  """``.mp4`` with mediapy (ffmpeg), ``.gif`` with Pillow."""
  ext = os.path.splitext(path)[1].lower()
  _make_parent(path)
  if ext == ".gif":
    from PIL import Image
    # One palette for the whole clip (from up to 8 frames), no dithering:
    # no palette flicker between frames, and dither noise does not compress.
    pick = np.unique(np.linspace(0, len(frames) - 1, min(8, len(frames))).astype(int))
    palette = Image.fromarray(np.concatenate([frames[i] for i in pick])).quantize(
        256, dither=Image.Dither.NONE)
    images = [Image.fromarray(np.ascontiguousarray(f)).quantize(palette=palette,
                                                                dither=Image.Dither.NONE)
              for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=1000.0 / fps,
                   loop=0)
  elif ext == ".mp4":
    if not ffmpeg_available():
      raise ValueError(f"out={path!r} is invalid here: .mp4 needs mediapy and the ffmpeg "
                       "program (write a .gif or a --strip .png instead)")
    import mediapy
    mediapy.write_video(path, frames, fps=fps)
  else:
    raise ValueError(f"out={path!r} is invalid: accepted extensions are {VIDEO_EXTENSIONS}")


def frame_strip(frames: np.ndarray, n: int) -> np.ndarray:
  """``n`` frames evenly spread over the episode (first and last included),
  side by side: (height, n * width, 3). Fewer frames than n repeat."""
  pick = np.round(np.linspace(0, len(frames) - 1, n)).astype(int)
  return np.concatenate([frames[i] for i in pick], axis=1)


# ----------------------------------------------------------------------------
# The whole command


def render_policy(run_dir: str, out: Optional[str] = None, strip: Optional[str] = None,
                  scene: Optional[str] = None, family: Optional[str] = None,
                  seconds: float = 10.0, fps: int = 30, width: int = 640, height: int = 480,
                  seed: int = 0, strip_frames: int = 6, loaded=None, verbose: bool = True) -> dict:
  """Roll out a trained run's policy for one episode and write a video and/or a
  frame strip (module doc); returns what was done (frames, outcome, paths).
  ``loaded``: ``train.load_policy(run_dir)``'s result, to reuse it."""
  check_video_args(run_dir, out, strip, scene, family, seconds, fps, width, height, seed,
                   strip_frames)
  from mjx_loco import train
  run, params = train.load_policy(run_dir) if loaded is None else loaded
  env = rollout_env(run, scene)
  tasks, label, note = episode_task(env, scene, family, seed)
  if note and verbose:
    print(note)
  route = scene_route_length(env, tasks) if scene is not None else None
  episode = record_episode(env, run.policy, params, tasks, seed, seconds, route)
  frames = render_episode(env.config, episode, fps, width, height)
  if out is not None:
    write_video(out, frames, fps)
  if strip is not None:
    _write_png(strip, frame_strip(frames, strip_frames))
  info = dict(label=label, frames=len(frames), steps=episode["steps"],
              seconds=episode["steps"] * episode["dt"], outcome=outcome(episode),
              tcr=episode["metrics"].get("tcr"), out=out, strip=strip, note=note,
              shape=frames.shape, physics_hz=round(1.0 / env.config.physics.physics_dt))
  if verbose:
    wrote = " and ".join(p for p in (out, strip) if p)
    print(f"{label}: {info['steps']} policy steps ({info['seconds']:.2f} s, {info['outcome']}) "
          f"at {info['physics_hz']} Hz physics, "
          f"{len(frames)} frames {width}x{height} at {fps} fps; wrote {wrote}")
  return info


_EVAL_ENVS: dict = {}


def rollout_env(run, scene: Optional[str] = None):
  """The env a video's episode runs in: the run's evaluation env (its
  evaluation physics: 1 kHz for a run trained at ``--physics fast``, as
  ``evaluate`` sees the policy); for a scene, that env in the evaluation
  model variant (people and obstacle bodies)."""
  return run.eval_env if scene is None else eval_env(run)


def eval_env(run):
  """The run's evaluation environment (``Run.eval_env``: its evaluation
  physics) in the evaluation model variant (one per config)."""
  from mjx_loco.env import NavEnv
  cfg = dataclasses.replace(run.eval_env.config, model_variant="eval")
  if cfg not in _EVAL_ENVS:
    _EVAL_ENVS[cfg] = NavEnv(cfg)
  return _EVAL_ENVS[cfg]


def main(argv: Optional[Sequence[str]] = None):
  from mjx_loco import scenes, terrain
  p = argparse.ArgumentParser(prog="python -m mjx_loco.render", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("run_dir", nargs="?", metavar="RUN_DIR",
                 help="training output directory (policy/ or checkpoints/) whose policy to roll "
                      "out; not with --still")
  p.add_argument("out", nargs="?", metavar="OUT",
                 help=f"video to write ({', '.join(VIDEO_EXTENSIONS)}; .mp4 needs ffmpeg); "
                      "optional with --strip")
  p.add_argument("--still", metavar="OUT.png", default=None,
                 help="write a still image of the robot standing on a showcase terrain to this "
                      "PNG (no RUN_DIR)")
  p.add_argument("--scene", default=None, metavar="NAME",
                 help=f"held-out scene to roll out on: {', '.join(scenes.SCENES)}")
  p.add_argument("--family", default=None, metavar="FAMILY",
                 help=f"training-family task instead: {', '.join(terrain.FAMILIES)} "
                      "(default without --scene: the run's first training family)")
  p.add_argument("--seconds", type=float, default=10.0,
                 help="longest episode shown (s, in (0, 600]; the episode may end sooner); "
                      "default 10")
  p.add_argument("--fps", type=int, default=30, help="frames per second, [1, 240]; default 30")
  p.add_argument("--width", type=int, default=None,
                 help="frame width in pixels, [16, 4096]; default 640 (--still: 960)")
  p.add_argument("--height", type=int, default=None,
                 help="frame height in pixels, [16, 4096]; default 480 (--still: 540)")
  p.add_argument("--seed", type=int, default=0,
                 help="seed of the task (terrain, start, target) and the episode; default 0")
  p.add_argument("--strip", metavar="OUT.png", default=None,
                 help="also (or instead of OUT) write a frame strip: --strip-frames frames "
                      "side by side")
  p.add_argument("--strip-frames", type=int, default=6,
                 help="frames in the --strip image, [1, 64]; default 6")
  # intermixed: RUN_DIR and OUT may stand on either side of the flags
  args = p.parse_intermixed_args(argv)
  if args.still is not None:
    width = 960 if args.width is None else args.width
    height = 540 if args.height is None else args.height
    for name, v in (("width", width), ("height", height)):
      if not 16 <= v <= MAX_SIZE:
        raise ValueError(f"--{name}={v} is invalid: accepted range is [16, {MAX_SIZE}]")
    if args.run_dir is not None:
      raise ValueError(f"run_dir={args.run_dir!r} is invalid with --still: accepted is none")
    render_still(args.still, width, height, args.seed)
    print(f"wrote {args.still}")
    return 0
  if args.run_dir is None:
    raise ValueError("run_dir=None is invalid: accepted is a training output directory "
                     "(or --still OUT.png)")
  render_policy(args.run_dir, args.out, args.strip, args.scene, args.family, args.seconds,
                args.fps, 640 if args.width is None else args.width,
                480 if args.height is None else args.height, args.seed, args.strip_frames)
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
