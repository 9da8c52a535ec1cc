"""Videos of a trained policy (issue 8): ``python -m mjx_loco.render RUN_DIR
--scene NAME out.mp4``. Uses the committed CPU run and very short episodes
(0.3 s at 10 fps, 64 x 48 pixels); the policy is loaded once, and one
compilation per environment variant (family: training model; scene: the
evaluation model with people) serves every test through module fixtures.

Skipped only where no offscreen GL exists (as the still-image test does).
.mp4 needs the ffmpeg program: where it is missing, the video test writes a
GIF (Pillow) and checks that .mp4 is refused with a clear error.
"""

import copy
import math
import os

import numpy as np
import pytest

from mjx_loco import render

RUN_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "experiments", "results", "cpu_default_2026-12-14b")
W, H, FPS, SECONDS = 64, 48, 10, 0.3
N_FRAMES = int(math.floor(SECONDS * FPS + 1e-6)) + 1   # t = 0 and the end both shown


@pytest.fixture(scope="module")
def gl():
  import mujoco
  try:
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1' type='sphere'/>"
                                           "</worldbody></mujoco>")
    r = mujoco.Renderer(model, 16, 16)
    r.close()
  except Exception as e:  # no offscreen GL on this machine
    pytest.skip(f"offscreen GL unavailable: {e!r}")


@pytest.fixture(scope="module")
def loaded():
  from mjx_loco import train
  return train.load_policy(RUN_DIR)


def _gif_frames(path):
  from PIL import Image
  with Image.open(path) as im:
    frames = []
    for i in range(im.n_frames):
      im.seek(i)
      frames.append(np.asarray(im.convert("RGB")))
    return im.size, np.stack(frames)


@pytest.fixture(scope="module")
def family_clip(gl, loaded, tmp_path_factory):
  d = tmp_path_factory.mktemp("render")
  ext = ".mp4" if render.ffmpeg_available() else ".gif"
  out, strip = str(d / f"flat{ext}"), str(d / "flat_strip.png")
  info = render.render_policy(RUN_DIR, out, strip, family="flat", seconds=SECONDS, fps=FPS,
                              width=W, height=H, seed=0, strip_frames=3, loaded=loaded)
  return info, out, strip


def test_video_has_the_expected_size_and_frame_count(family_clip):
  info, out, _ = family_clip
  assert os.path.getsize(out) > 500
  assert info["steps"] == 30 and info["outcome"] == "running"  # 0.3 s at 100 Hz, not ended
  assert info["frames"] == N_FRAMES and info["shape"] == (N_FRAMES, H, W, 3)
  if out.endswith(".mp4"):
    import mediapy
    video = mediapy.read_video(out)
    assert video.shape == (N_FRAMES, H, W, 3)
  else:
    size, frames = _gif_frames(out)
    assert size == (W, H)
    assert frames.shape == (N_FRAMES, H, W, 3)
    # real pictures: sky, terrain, robot and target; the robot moves between frames
    assert len(np.unique(frames[0].reshape(-1, 3), axis=0)) > 30
    assert all(np.any(a != b) for a, b in zip(frames[:-1], frames[1:]))


def test_frame_strip_needs_no_ffmpeg(family_clip):
  from PIL import Image
  _, _, strip = family_clip
  with Image.open(strip) as im:
    assert im.size == (3 * W, H)
    pixels = np.asarray(im.convert("RGB"))
  red = (pixels[..., 0] > 150) & (pixels[..., 1] < 80) & (pixels[..., 2] < 80)
  assert red.any()  # the target marker is drawn


def test_mp4_without_ffmpeg_is_refused_before_anything_runs(tmp_path):
  if render.ffmpeg_available():
    pytest.skip("ffmpeg is installed here: .mp4 is written (see the video test)")
  with pytest.raises(ValueError, match="ffmpeg"):
    render.main([RUN_DIR, "--family", "flat", str(tmp_path / "x.mp4")])


def test_scene_clip_with_people(gl, loaded, tmp_path):
  # dynamic_env on the run's 6 x 6 m grid: the narrowed office sizes, the
  # evaluation model variant, people drawn from their mocap poses.
  out = str(tmp_path / "dyn.gif")
  info = render.render_policy(RUN_DIR, out, scene="dynamic_env", seconds=SECONDS, fps=FPS,
                              width=W, height=H, seed=0, loaded=loaded)
  assert "narrowed" in info["note"]
  size, frames = _gif_frames(out)
  assert size == (W, H) and len(frames) == info["frames"] >= 1
  env = render.eval_env(loaded[0])
  tasks, _, _ = render.episode_task(env, scene="dynamic_env", seed=0)
  episode = render.record_episode(env, loaded[0].policy, loaded[1], tasks, 0, SECONDS)
  active = np.asarray(tasks.obstacles.active)[0]
  assert active.any()
  moved = np.linalg.norm(episode["mocap"][-1] - episode["mocap"][0], axis=-1)
  assert (moved[active] > 0.05).all() and (moved[~active] == 0).all()
  # The clip's time limit allows for the route, as in the scene evaluation;
  # a clip shorter than either limit is the same episode.
  route = render.scene_route_length(env, tasks)
  assert route.shape == (1,) and np.isfinite(route).all()
  assert route[0] >= 0.9 * float(np.asarray(tasks.d0)[0])
  again = render.record_episode(env, loaded[0].policy, loaded[1], tasks, 0, SECONDS, route)
  np.testing.assert_array_equal(again["qpos"], episode["qpos"])
  d0 = np.asarray(tasks.d0)
  assert episode["time_limit"] == int(env.config.time_limit_steps(np.float32(d0[0])))
  assert again["time_limit"] == int(env.config.time_limit_steps(
      np.float32(max(d0[0], route[0]))))


def test_scene_config_fits_the_run_grid(loaded):
  from mjx_loco import scenes
  cfg, note = render.scene_config_for(loaded[0].cfg.env.terrain)
  assert cfg.terrain == loaded[0].cfg.env.terrain and "6 x 6 m" in note
  assert scenes.SceneConfig().office.corridor_width.hi > cfg.office.corridor_width.hi


@pytest.mark.parametrize("argv, text", [
    (["--scene", "moon", "x.gif"], "scene='moon'"),
    (["--family", "lava", "x.gif"], "family='lava'"),
    (["--seconds", "0", "x.gif"], "seconds=0.0"),
    (["--seconds", "-1", "x.gif"], "seconds"),
    (["--fps", "0", "x.gif"], "fps=0"),
    (["--width", "0", "x.gif"], "width=0"),
    (["--height", "-5", "x.gif"], "height=-5"),
    (["x.avi"], "out='x.avi'"),
    (["--strip", "s.jpg"], "strip='s.jpg'"),
    ([], "out=None"),
])
def test_bad_inputs_raise_value_errors_naming_the_field(argv, text, tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)   # nothing is written, but never into the repo
  with pytest.raises(ValueError, match="accepted") as e:
    render.main([RUN_DIR] + argv)
  assert text in str(e.value)


def test_missing_run_dir_is_refused(tmp_path):
  with pytest.raises(ValueError, match="run_dir="):
    render.main([str(tmp_path / "nope"), "--family", "flat", "x.gif"])
  with pytest.raises(ValueError, match="no policy/ or checkpoints/"):
    render.main([str(tmp_path), "--family", "flat", "x.gif"])


def test_help_documents_every_flag(capsys):
  with pytest.raises(SystemExit):
    render.main(["--help"])
  out = capsys.readouterr().out
  for flag in ("RUN_DIR", "OUT", "--scene", "--family", "--seconds", "--fps", "--width",
               "--height", "--seed", "--strip", "--strip-frames", "--still"):
    assert flag in out


def test_rollouts_use_the_runs_evaluation_physics(loaded):
  """A run trained at one physics and evaluated at another is rendered at
  the evaluation physics, as ``evaluate`` sees it (scenes and families)."""
  import dataclasses
  from mjx_loco import robot
  run = loaded[0]
  env = render.eval_env(run)
  assert env.config.physics == run.eval_env.config.physics and env.config.model_variant == "eval"
  other = "paper" if run.cfg.env.physics != robot.physics_preset("paper") else "fast"
  twin = copy.copy(run)
  twin.cfg = dataclasses.replace(run.cfg, eval_physics=other)
  twin.__dict__.pop("eval_env", None)
  assert render.eval_env(twin).config.physics == robot.physics_preset(other)
  assert render.eval_env(twin).config.model_variant == "eval"
  # what render_policy steps: families at the evaluation physics too
  assert render.rollout_env(twin).config.physics == robot.physics_preset(other)
  assert render.rollout_env(twin, "maze").config.model_variant == "eval"
  assert render.rollout_env(run).config.physics == run.eval_env.config.physics
