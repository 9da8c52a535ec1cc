"""The GPU benchmark script runs end to end at toy size on CPU (CI smoke test)."""

import json
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks"))

import gpu_suite  # noqa: E402


def test_gpu_suite_quick_physics(tmp_path):
  out = tmp_path / "suite.json"
  # two of the four rows (each compiles its own physics): the preset swap
  # and the extra shin geoms; the others are config values of the same code
  report = gpu_suite.main(["--quick", "--sections", "physics", "--sizes", "2", "--physics",
                           "fast,paper+shin_collision", "--out", str(out)])
  rows = report["physics"]
  assert {r["label"] for r in rows} == {"fast", "paper+shin_collision"}
  for r in rows:
    assert r["finite"] and r["physics_steps_per_s"] > 0 and r["num_envs"] == 2
  assert json.loads(out.read_text())["physics"] == rows


def test_sizes_reach_the_env_section(monkeypatch):
  """``--sizes`` is passed to the env section; without it the section keeps its own default."""
  import types
  seen = []
  fake = types.ModuleType("gpu_env")
  fake.run = lambda report, quick, sizes=None: seen.append(sizes)
  monkeypatch.setitem(sys.modules, "gpu_env", fake)
  gpu_suite.main(["--quick", "--sections", "env", "--sizes", "3,5"])
  gpu_suite.main(["--quick", "--sections", "env"])
  assert seen == [[3, 5], None]


def test_gpu_env_rejects_unknown_variants():
  import gpu_env
  from mjx_loco import env as E
  with pytest.raises(ValueError, match="variants"):
    gpu_env.measure(E.env_preset("tiny"), 2, 1, 10, variants=("plain", "fast"))
  with pytest.raises(ValueError, match="variants"):
    gpu_env.measure(E.env_preset("tiny"), 2, 1, 10, variants=())
  with pytest.raises(ValueError, match="variants"):  # run: before any size is tried
    gpu_env.run({}, True, sizes=[2], variants=("resets", "fast"))


def test_compile_time_rejects_unknown_pieces():
  import compile_time
  with pytest.raises(ValueError, match="pieces"):
    compile_time.measure("tiny", 2, pieces=("reset", "train"))


def test_compile_time_level0_is_undone_when_the_call_ends():
  """``measure(level0=True)`` sets JAX's process-wide optimisation switch for
  its own compiles only: a caller's setting is back afterwards, even when the
  call fails (here at the preset, after the switch, before any compile)."""
  import jax
  import compile_time
  before = jax.config.read("jax_disable_most_optimizations")
  cache_dir = jax.config.jax_compilation_cache_dir
  jax.config.update("jax_disable_most_optimizations", False)
  jax.config.update("jax_compilation_cache_dir", None)   # measure refuses a warm cache
  try:
    with pytest.raises(ValueError, match="preset='nope' is invalid"):
      compile_time.measure("nope", 2, level0=True)
    assert jax.config.read("jax_disable_most_optimizations") is False
  finally:
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_disable_most_optimizations", before)


def test_section_flags_reach_lidar_and_env(monkeypatch):
  """``--lidar-light`` and ``--env-variants`` reach their sections' ``run``."""
  import types
  seen = {}
  fake_lidar = types.ModuleType("gpu_lidar")
  fake_lidar.run = lambda report, quick, light=False: seen.setdefault("light", []).append(light)
  fake_env = types.ModuleType("gpu_env")
  fake_env.run = lambda report, quick, sizes=None, **kw: seen.setdefault("env", []).append(kw)
  import gpu_env
  fake_env.check_variants = gpu_env.check_variants
  monkeypatch.setitem(sys.modules, "gpu_lidar", fake_lidar)
  monkeypatch.setitem(sys.modules, "gpu_env", fake_env)
  gpu_suite.main(["--quick", "--sections", "lidar,env", "--lidar-light",
                  "--env-variants", "plain,resets"])
  gpu_suite.main(["--quick", "--sections", "lidar,env"])
  assert seen == {"light": [True, False], "env": [{"variants": ["plain", "resets"]}, {}]}


def test_bad_env_variants_fail_before_any_section(monkeypatch):
  import types
  ran = []
  fake = types.ModuleType("gpu_lidar")
  fake.run = lambda report, quick, light=False: ran.append("lidar")
  monkeypatch.setitem(sys.modules, "gpu_lidar", fake)
  with pytest.raises(ValueError, match="variants"):
    gpu_suite.main(["--quick", "--sections", "lidar,env", "--env-variants", "plain,fast"])
  assert ran == []


def test_gpu_lidar_light_measures_only_the_share():
  """The light LiDAR section times the default cast and the per-policy-step
  scan (every step and at the default refresh), and nothing else."""
  import gpu_lidar
  report = {}
  gpu_lidar.run(report, True, light=True)
  assert report["light"] is True
  for k in ("scan_16x32_s", "scan_per_policy_step_every_step_s",
            "scan_per_policy_step_default_refresh_s",
            "scan_per_policy_step_every_step_whole_reach_s"):
    assert report[k] > 0
  # The whole-reach search sees the same scene: same hits, distances to rounding.
  assert report["whole_reach_hitmiss_agree"] == 1.0
  assert report["whole_reach_max_abs_diff"] < 1e-5
  for k in ("tuning", "round1_window_fraction", "scan_16x32_vmapped_per_env_s"):
    assert k not in report


def test_checkpoint_size_counts_the_stripped_state():
  import checkpoint_size
  out = checkpoint_size.main(["--preset", "tiny", "--envs", "3"])
  assert out["full_bytes"] > out["terrains_stripped_bytes"] > out["stored_bytes"] > 0
  assert out["stored_per_env_data_bytes"] < 0.1 * out["terrains_stripped_per_env_data_bytes"]
  with pytest.raises(ValueError, match="num_envs"):
    checkpoint_size.measure("tiny", 0)


def test_lidar_share_uses_the_paper_row_at_the_scans_env_count():
  """Issue 5's ratio: scan time over the ``paper`` policy step of the same
  env count from the same report; absent when either row is missing."""
  scan = dict(num_envs=4, scan_per_policy_step_every_step_s=0.002,
              scan_per_policy_step_default_refresh_s=0.0002)
  physics = [dict(label="fast", num_envs=4, env_steps_per_s=4000),
             dict(label="paper", num_envs=8, env_steps_per_s=8000),
             dict(label="paper", num_envs=4, env_steps_per_s=400)]   # 10 ms per policy step
  share = gpu_suite.lidar_share(dict(lidar=scan, physics=physics))
  assert share["num_envs"] == 4
  assert share["physics_policy_step_s"] == pytest.approx(0.01)
  assert share["every_step"] == pytest.approx(0.2)
  assert share["default_refresh"] == pytest.approx(0.02)
  assert "every_step_whole_reach" not in share
  scan["scan_per_policy_step_every_step_whole_reach_s"] = 0.003
  share = gpu_suite.lidar_share(dict(lidar=scan, physics=physics))
  assert share["every_step_whole_reach"] == pytest.approx(0.3)
  assert gpu_suite.lidar_share(dict(lidar=scan, physics=physics[:2])) is None
  assert gpu_suite.lidar_share(dict(physics=physics)) is None
  assert gpu_suite.lidar_share(dict(lidar=dict(num_envs=4, error="x"), physics=physics)) is None


def test_precompile_env_needs_the_cache_and_the_env_section(monkeypatch):
  with pytest.raises(ValueError, match="env section"):
    gpu_suite.main(["--quick", "--sections", "lidar", "--precompile-env"])
  monkeypatch.setenv("MJX_LOCO_JAX_CACHE", "")
  with pytest.raises(ValueError, match="MJX_LOCO_JAX_CACHE"):
    gpu_suite.main(["--quick", "--sections", "env", "--precompile-env"])
  import gpu_env
  with pytest.raises(ValueError, match="MJX_LOCO_JAX_CACHE"):
    gpu_env.precompile_sizes(True, [2])


def test_precompiled_env_sizes_are_timed_from_the_cache(tmp_path, monkeypatch):
  """``precompile_sizes`` compiles a size in its own subprocess; timing it
  afterwards (``run(isolate=True)``, in a fresh process: a size traced in a
  process that traced another misses the cache) loads every program from the
  cache (no new entry), and the row names the cache. One size: each size is
  its own pair of processes, and the loops over several sizes are covered
  without compiling (in the two tests below: a fake child runs two isolated
  sizes; the timeout test starts two precompile processes at once)."""
  import gpu_env
  cache = tmp_path / "cache"
  monkeypatch.setenv("MJX_LOCO_JAX_CACHE", str(cache))
  pre = gpu_env.precompile_sizes(True, [2], variants=("plain",))
  assert pre["processes"] == 1 and not any("error" in r for r in pre["rows"]), pre
  assert [r["num_envs"] for r in pre["rows"]] == [2]
  assert all(r["plain_compile_s"] > 0 for r in pre["rows"])
  entries = sorted(os.listdir(cache))
  assert entries  # the reset and the scan compile for over a second each on CPU
  report = {}
  gpu_env.run(report, True, sizes=[2], repeats=1, variants=("plain",), isolate=True)
  assert report["isolated_sizes"] is True
  assert [r["num_envs"] for r in report["rows"]] == [2], report
  for row in report["rows"]:
    assert row["compile_cache"] == str(cache) and row["plain"]["env_steps_per_s"] > 0
  assert sorted(os.listdir(cache)) == entries  # every compile was a cache hit


def test_isolated_size_that_fails_is_recorded(monkeypatch):
  """``--isolate`` reaches ``run``; a size whose process fails is an error
  row, and the sweep goes on."""
  import gpu_env

  def fake_child(quick, n, *args):
    if n == 2:
      raise RuntimeError(f"exit {n}")
    return dict(num_envs=n, plain={})
  monkeypatch.setattr(gpu_env, "_measure_in_subprocess", fake_child)
  report = gpu_env.main(["--quick", "--sizes", "2,5", "--variants", "plain", "--isolate"])
  assert report["isolated_sizes"] is True
  assert report["rows"][0] == dict(num_envs=2, error="RuntimeError: exit 2")
  assert report["rows"][1]["num_envs"] == 5


def test_precompile_that_overruns_its_time_is_killed_and_reported(tmp_path, monkeypatch):
  import gpu_env
  monkeypatch.setenv("MJX_LOCO_JAX_CACHE", str(tmp_path / "cache"))
  pre = gpu_env.precompile_sizes(True, [2, 3], variants=("plain",), timeout_s=1.0)
  assert [r["num_envs"] for r in pre["rows"]] == [2, 3]
  for r in pre["rows"]:   # starting and compiling an MJX env takes far longer than 1 s
    assert r["error"].startswith("not compiled within 1.0 s (killed)"), r


class _Parsed(Exception):
  pass


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEVICE_CALL = os.path.join(ROOT, "benchmarks", "device_call.sh")


def _dry_run(phase, out, **env):
  """``DRY_RUN=1 bash device_call.sh PHASE``: the process and the pieces it
  logged, each split into its argv."""
  import shlex
  import subprocess
  proc = subprocess.run(["bash", DEVICE_CALL, phase], cwd=ROOT, capture_output=True, text=True,
                        env=dict(os.environ, DRY_RUN="1", OUT=str(out), **env))
  status = out / "status.txt"
  lines = status.read_text().splitlines() if status.exists() else []
  return proc, [shlex.split(l[2:]) for l in lines if l.startswith("+ ")]


@pytest.mark.parametrize("phase", ["bench", "sweep", "train", "resume", "eval", "resume_eval",
                                   "lidar", "ppo", "ours", "probe"])
def test_device_call_pieces_parse_and_fit_one_device_command(phase, tmp_path, monkeypatch):
  """``benchmarks/device_call.sh PHASE`` (dry run): every piece is under a
  ``timeout``, the timeouts sum to what one 10-minute device command holds
  beside the wheel install, and every piece's flags are accepted by its
  program's own parser (a renamed flag fails here, not on the GPU)."""
  import argparse
  import subprocess
  proc, pieces = _dry_run(phase, tmp_path / "out")
  assert proc.returncode == 0, proc.stderr
  assert pieces
  import gpu_lidar
  import gpu_train
  import peer_ppo
  from experiments import physics_transfer, scan_probe
  from mjx_loco import train
  mains = {"experiments/scan_probe.py": scan_probe.main, "benchmarks/gpu_suite.py": gpu_suite.main, "mjx_loco.train": train.main,
           "experiments/physics_transfer.py": physics_transfer.main,
           "benchmarks/gpu_lidar.py": gpu_lidar.main, "benchmarks/gpu_train.py": gpu_train.main,
           "benchmarks/peer_ppo.py": peer_ppo.main}
  original = argparse.ArgumentParser.parse_args

  def parse_then_stop(self, args=None, namespace=None):
    raise _Parsed(original(self, args, namespace))
  monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
  total = 0
  for cmd in pieces:
    assert cmd[0] == "timeout" and cmd[2] == "python", cmd
    total += int(cmd[1])
    program, argv = (cmd[4], cmd[5:]) if cmd[3] == "-m" else (cmd[3], cmd[4:])
    with pytest.raises(_Parsed) as parsed:
      mains[program](argv)
    if "--families" in argv:   # checked after parsing by the programs: a typo fails here
      from mjx_loco import terrain
      names = argv[argv.index("--families") + 1].split(",")
      assert set(names) <= set(terrain.FAMILIES), (phase, names)
    if program == "mjx_loco.train":
      # start-up and the task pool's reset run before the --minutes budget
      # starts: 84 s for the GPU preset on a cold H100
      # (experiments/results/gpu_fast_2026-12-14), 96 s for a resume on a
      # warm H200 (experiments/results/gpu_fast_2026-12-20_0a2ce1f)
      assert parsed.value.args[0].minutes * 60 + 100 <= int(cmd[1])
  assert total <= 590, (phase, total)
  usage = subprocess.run(["bash", DEVICE_CALL, "nope"], cwd=ROOT, capture_output=True, text=True)
  assert usage.returncode == 2 and "usage" in usage.stderr


def test_device_call_resume_eval_without_the_baseline_resumes_for_4_minutes(tmp_path,
                                                                         monkeypatch):
  """``NO_BASELINE=1``: the evaluation of the policy alone, and the resume
  gets the 4 minutes that make 10 with ``train``'s 6, within one command."""
  proc, pieces = _dry_run("resume_eval", tmp_path / "nb", NO_BASELINE="1", VARIANT="blind")
  assert proc.returncode == 0, proc.stderr
  resume, evaluation = pieces
  assert resume[resume.index("--minutes") + 1] == "4"
  assert 4 * 60 + 100 <= int(resume[1]) and int(resume[1]) + int(evaluation[1]) <= 590
  assert "--no-baseline" in evaluation and evaluation[4] == "runs/g10_blind"
  _, plain = _dry_run("resume_eval", tmp_path / "plain")
  assert "--no-baseline" not in plain[1] and plain[0][plain[0].index("--minutes") + 1] == "3.25"


def test_device_call_minutes_sizes_the_training_calls(tmp_path):
  for phase, slack in (("resume", 110), ("train", 160)):
    proc, pieces = _dry_run(phase, tmp_path / f"m_{phase}", MINUTES="2.5")
    assert proc.returncode == 0, proc.stderr
    cmd = pieces[0]
    assert cmd[cmd.index("--minutes") + 1] == "2.5" and int(cmd[1]) == 2.5 * 60 + slack
  for phase, minutes in (("resume", "6.5"), ("train", "6")):
    _, plain = _dry_run(phase, tmp_path / f"plain_{phase}")
    assert plain[0][plain[0].index("--minutes") + 1] == minutes and plain[0][1] == "520"
  # resume_eval: the resume shrinks, never grows past its default (refused:
  # the evaluation needs the rest of the command); the evaluation keeps its time
  proc, (resume, evaluation) = _dry_run("resume_eval", tmp_path / "m_re", MINUTES="2.5",
                                        NO_BASELINE="1")
  assert proc.returncode == 0, proc.stderr
  assert resume[resume.index("--minutes") + 1] == "2.5" and int(resume[1]) == 2.5 * 60 + 105
  assert int(evaluation[1]) == 235
  for bad in ("9", "0", "x"):
    proc, logged = _dry_run("resume_eval", tmp_path / f"m_re{bad}", MINUTES=bad, NO_BASELINE="1")
    assert proc.returncode == 2 and f"MINUTES={bad}" in proc.stderr and not logged
  # train and resume refuse the same way (a value past the default, not a
  # number, or Python text: it reaches Python as an argument, never as code)
  for i, (phase, bad) in enumerate((("train", "6.5"), ("resume", "7"), ("train", "nan"),
                                    ("resume", "1') or print('x"))):
    proc, logged = _dry_run(phase, tmp_path / f"m_bad{i}", MINUTES=bad)
    assert proc.returncode == 2 and f"MINUTES={bad}: accepted range" in proc.stderr, proc.stderr
    assert not logged


def test_device_call_training_phases_take_the_variant(tmp_path):
  """``VARIANT=blind`` gives the training phases the ablation's flag and its
  own run directory (the full run's checkpoints stay apart); a variant the
  phases cannot run is refused before anything starts."""
  def pieces(variant, phase):
    proc, logged = _dry_run(phase, tmp_path / f"{variant}_{phase}", VARIANT=variant)
    assert proc.returncode == 0, proc.stderr
    return logged
  for phase in ("train", "resume", "resume_eval"):
    train_cmd = pieces("blind", phase)[0]
    assert train_cmd[train_cmd.index("--variant") + 1] == "blind"
    run_flag = "--out" if phase == "train" else "--resume"
    assert train_cmd[train_cmd.index(run_flag) + 1] == "runs/g10_blind"
    full_cmd = pieces("full", phase)[0]
    assert full_cmd[full_cmd.index(run_flag) + 1] == "runs/g10"
  assert pieces("blind", "resume_eval")[1][4] == "runs/g10_blind"
  # DISCOUNT: the flag on every training piece, a run directory of its own
  for phase in ("train", "resume", "resume_eval"):
    _, logged = _dry_run(phase, tmp_path / f"d_{phase}", VARIANT="blind", DISCOUNT="0.995")
    train_cmd = logged[0]
    assert train_cmd[train_cmd.index("--discount") + 1] == "0.995"
    run_flag = "--out" if phase == "train" else "--resume"
    assert train_cmd[train_cmd.index(run_flag) + 1] == "runs/g10_blind_d0.995"
    assert "--discount" not in pieces("blind", phase)[0]
  assert _dry_run("resume_eval", tmp_path / "d_eval", DISCOUNT="0.995")[1][1][4] == "runs/g10_d0.995"
  _, logged = _dry_run("resume_eval", tmp_path / "s_eval", STEERING="0.5", NO_BASELINE="1")
  assert logged[0][logged[0].index("--steering") + 1] == "0.5"
  assert logged[0][logged[0].index("--resume") + 1] == "runs/g10_s0.5" == logged[1][4]
  _, logged = _dry_run("train", tmp_path / "m_train", STEERING="0.5", SYMMETRY="1")
  assert logged[0][logged[0].index("--symmetry-cost") + 1] == "1"
  assert logged[0][logged[0].index("--out") + 1] == "runs/g10_s0.5_m1"
  _, logged = _dry_run("resume_eval", tmp_path / "r_eval", REWARD_SCALING="0.01", NO_BASELINE="1")
  assert logged[0][logged[0].index("--reward-scaling") + 1] == "0.01"
  assert logged[0][logged[0].index("--resume") + 1] == "runs/g10_r0.01" == logged[1][4]
  _, logged = _dry_run("train", tmp_path / "g_train", SYMMETRY="1", MAX_GRAD_NORM="100")
  assert logged[0][logged[0].index("--max-grad-norm") + 1] == "100"
  assert logged[0][logged[0].index("--out") + 1] == "runs/g10_m1_g100"
  _, logged = _dry_run("resume_eval", tmp_path / "p_eval", STEERING="0.5", SYMMETRY="1",
                       RANDOM_PHASE="1", NO_BASELINE="1")
  assert "--random-initial-phase" in logged[0]
  assert logged[0][logged[0].index("--resume") + 1] == "runs/g10_s0.5_m1_p" == logged[1][4]
  bad, logged = _dry_run("train", tmp_path / "p_bad", RANDOM_PHASE="yes")
  assert bad.returncode == 2 and "RANDOM_PHASE=yes" in bad.stderr and not logged
  _, logged = _dry_run("resume_eval", tmp_path / "n_eval", STEERING="0.5", SYMMETRY="1",
                       RANDOM_PHASE="1", NORMALIZE_LIDAR="1", NO_BASELINE="1")
  assert "--normalize-lidar" in logged[0]
  assert logged[0][logged[0].index("--resume") + 1] == "runs/g10_s0.5_m1_p_n" == logged[1][4]
  for env, name in (({"NORMALIZE_LIDAR": "yes"}, "NORMALIZE_LIDAR=yes"),
                    ({"NORMALIZE_LIDAR": "1", "VARIANT": "blind"}, "NORMALIZE_LIDAR=1")):
    bad, logged = _dry_run("train", tmp_path / "n_bad", **env)
    assert bad.returncode == 2 and name in bad.stderr and not logged
  _, logged = _dry_run("resume_eval", tmp_path / "x_eval", STEERING="0.5", RANDOM_PHASE="1",
                       MAX_STD="0.1", NO_BASELINE="1")
  assert logged[0][logged[0].index("--max-noise-std") + 1] == "0.1"
  assert logged[0][logged[0].index("--resume") + 1] == "runs/g10_s0.5_p_x0.1" == logged[1][4]
  _, logged = _dry_run("train", tmp_path / "kl_train", STEERING="0.5", ENTROPY_COST="0",
                       LR_SCHEDULE="adaptive_kl")
  assert logged[0][logged[0].index("--lr-schedule") + 1] == "adaptive_kl"
  assert logged[0][logged[0].index("--entropy-cost") + 1] == "0"
  assert logged[0][logged[0].index("--out") + 1] == "runs/g10_s0.5_e0_kl"
  bad, logged = _dry_run("train", tmp_path / "kl_bad", LR_SCHEDULE="cosine")
  assert bad.returncode == 2 and "LR_SCHEDULE=cosine" in bad.stderr and not logged
  _, logged = _dry_run("resume_eval", tmp_path / "w_eval", MAX_STD="0.1", NO_BASELINE="1",
                       REWARD_WEIGHTS="orientation=1,action_rate=1e-4")
  flags = [logged[0][i + 1] for i, a in enumerate(logged[0]) if a == "--reward-weight"]
  assert flags == ["orientation=1", "action_rate=1e-4"]
  assert (logged[0][logged[0].index("--resume") + 1] == "runs/g10_x0.1_worientation1_action_rate1e-4"
          == logged[1][4])
  bad, logged = _dry_run("train", tmp_path / "w_bad", REWARD_WEIGHTS="fall=1;rm")
  assert bad.returncode == 2 and "REWARD_WEIGHTS=fall=1;rm" in bad.stderr and not logged
  bad, logged = _dry_run("train", tmp_path / "bad", VARIANT="single_family")
  assert bad.returncode == 2 and "VARIANT=single_family" in bad.stderr and not logged


def test_continued_fractions_count_the_rays_each_round_leaves():
  """``gpu_lidar.continued_fractions`` (what sizes ``lidar.BATCH_SCHEDULE``'s
  buffers) reports, per span, shares that fall round by round, agree with
  its own ``rounds_max``, and grow when the search span shrinks: a span of
  2 block columns on a 4 m grid resolves fewer rays in round 1 than the
  whole reach (a ray whose candidate lies past its span must go on)."""
  import gpu_lidar
  from mjx_loco.heightfield import GridConfig
  grid = GridConfig(size_x=4.0, size_y=4.0)
  _, hfield, origins, dirs = gpu_lidar.benchmark_scene(grid, 4)
  rows = gpu_lidar.continued_fractions(grid, hfield, origins, dirs, spans=(None, 2),
                                       families=["a", "b", "a", "b"])
  assert [r["search_blocks"] for r in rows] == [None, 2]
  for r in rows:
    # Two families of two envs each (same ray count): their shares average
    # to the overall one, and no env exceeds the reported maximum.
    per_family = r["after_round_1_per_family"]
    assert sorted(per_family) == ["a", "b"]
    assert abs((per_family["a"] + per_family["b"]) / 2 - r["after_round_1"]) < 1e-9
    assert max(per_family.values()) <= r["after_round_1_per_env_max"] <= 1.0
    shares = [r["after_round_1"], r["after_round_2"], r["after_round_3"]]
    assert all(0.0 <= s <= 1.0 for s in shares)
    assert shares == sorted(shares, reverse=True)
    assert r["rounds_max"] >= 1
    for k, s in enumerate(shares, start=1):
      assert (s > 0.0) == (r["rounds_max"] > k)
  whole, short = rows
  assert short["after_round_1"] > whole["after_round_1"]
  assert short["rounds_max"] > whole["rounds_max"]


def test_env_scene_labels_each_env_with_its_pool_family():
  """``gpu_lidar.env_scene`` (the ``--terrains env`` scenes) names each env
  by the family its pooled terrain came from: on a flat + forest pool, the
  flat envs leave no ray for round 2 and the forest envs do (trunks make
  false candidates), so swapped labels would fail."""
  import gpu_lidar
  from mjx_loco import terrain
  from mjx_loco.heightfield import GridConfig
  tcfg = terrain.TerrainConfig(grid=GridConfig(size_x=6.0, size_y=6.0),
                               d0=terrain.Bounds(1.0, 2.5),
                               weights={"flat": 1.0, "forest": 1.0})
  heights, hfield, origins, dirs, names = gpu_lidar.env_scene(tcfg, 4)
  assert names == ["flat", "flat", "forest", "forest"]
  assert heights.shape == (4,) + tcfg.grid.shape
  assert float(abs(heights[:2]).max()) == 0.0   # the flat pair really is flat
  row, = gpu_lidar.continued_fractions(tcfg.grid, hfield, origins, dirs, spans=(16,),
                                       families=names)
  assert row["after_round_1_per_family"]["flat"] == 0.0
  assert row["after_round_1_per_family"]["forest"] > 0.0


def test_family_batches_time_each_family_alone_beside_the_mix():
  """``gpu_lidar.family_batch_times`` (``--family-batches``): one row per
  batch, the mixed pool first with ratio 1; a forest-only batch leaves rays
  for later rounds and a flat-only one none, so a batch built from the
  wrong family would fail. Bad families and sizes raise before any pool."""
  import gpu_lidar
  from mjx_loco import terrain
  from mjx_loco.heightfield import GridConfig
  tcfg = terrain.TerrainConfig(grid=GridConfig(size_x=6.0, size_y=6.0),
                               d0=terrain.Bounds(1.0, 2.5),
                               weights={"flat": 1.0, "forest": 1.0})
  with pytest.raises(ValueError, match="'lava' is not a terrain family"):
    gpu_lidar.family_batch_times(tcfg, 2, families=["lava"])
  with pytest.raises(ValueError, match="num_envs=0"):
    gpu_lidar.family_batch_times(tcfg, 0)
  report = gpu_lidar.family_batch_times(tcfg, 2, repeats=1)   # default: the mix's families
  mixed, flat, forest = report["rows"]
  assert [r["batch"] for r in report["rows"]] == ["mixed", "flat", "forest"]
  assert mixed["default_ratio_to_mixed"] == 1.0 and "default_compile_s" in mixed
  assert flat["after_round_1"] == 0.0 and flat["default_rounds_max"] == 1
  assert forest["after_round_1"] > 0.0 and forest["default_rounds_max"] > 1
  for row in report["rows"]:
    assert row["default_cast_s"] > 0 and 0.0 < row["hit_fraction"] <= 1.0
    assert row["default_ratio_to_mixed"] == pytest.approx(row["default_cast_s"]
                                                          / mixed["default_cast_s"])


def test_peer_ppo_rates_come_from_the_progress_calls():
  """``peer_ppo.summarize``: each gap between Brax's progress calls gives its
  own rate, the steady figure is the last gap's (the first, and on jax
  0.10 the second, hold a compilation), and the with-compile figure
  counts every step over the whole time; too few calls or bad flags raise
  before the peer is imported."""
  import peer_ppo
  calls = [(0, 100.0), (1000, 160.0), (2000, 200.0), (3000, 204.0)]
  rep = peer_ppo.summarize(calls)
  assert [g["env_steps_per_s"] for g in rep["gaps"]] == [17, 25, 250]
  assert [g["wall_s"] for g in rep["gaps"]] == [60.0, 40.0, 4.0]
  assert rep["steady_env_steps_per_s"] == 250
  assert rep["with_compile_env_steps_per_s"] == round(3000 / 104.0)
  assert rep["total_env_steps"] == 3000 and rep["progress_calls"] == 4
  with pytest.raises(ValueError, match="calls=2"):
    peer_ppo.summarize(calls[:2])
  for argv, text in ((["--evals", "2"], "evals=2"), (["--steps", "0"], "steps=0"),
                     (["--envs", "0"], "num_envs=0")):
    with pytest.raises(ValueError, match=text):
      peer_ppo.main(argv + ["--peers", "/nonexistent"])
