"""The zero-shot table scripts (issue 8) at toy scale, end to end, in-process.

One module fixture runs ``experiments/table2.py --smoke --rows flat,multi``,
then ``table3.py --smoke --rows full,blind`` on the same runs directory
(its full row IS Table II's multi row: reused, not retrained, its scene
evaluation read back) and ``foot_heights.py --smoke`` on the full run.
CPU budget (cold cache): two trainer compilations (the flat and multi rows
share one: same env, networks and PPO; blind has its own network), two
scene evaluations (full, blind), the 8 scene generators once, one foot
trace. Everything else reads what the fixture wrote, or fails before
compiling.
"""

import json
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from experiments import foot_heights, scene_eval, table2, table3, tables  # noqa: E402

SCENES = tables.SCENES


def _smoke_args(runs, out, rows):
  return ["--smoke", "--rows", rows, "--runs-dir", str(runs), "--out", str(out), "--quiet"]


def _mtimes(path):
  return {os.path.join(d, f): os.path.getmtime(os.path.join(d, f))
          for d, _, fs in os.walk(path) for f in fs}


# ----------------------------------------------------------------------------
# Bad flags: ValueError before anything is trained or compiled


# no_training (root conftest.py): train.train and train.load_policy refuse to run


@pytest.mark.parametrize("argv, text", [
    (["--per-scene", "0"], "per_scene=0"),
    (["--seeds", "0,x"], "seeds='0,x'"),
    (["--seeds", "1,1"], "seeds=(1, 1)"),
    (["--seeds", ""], "seeds=''"),
    (["--rows", "flat,lava"], "rows='flat,lava'"),
    (["--rows", "full"], "rows='full'"),          # a Table III row
    (["--minutes", "-1"], "minutes=-1.0"),
    (["--steps", "0"], "steps=0"),
    (["--steps", "ten"], "--steps"),
    (["--envs", "0"], "envs=0"),
    (["--preset", "tpu"], "preset='tpu'"),
    (["--smoke", "--preset", "gpu"], "preset='gpu'"),
    (["--eval-physics", "warp"], "eval_physics='warp'"),
    (["--train-physics", "warp"], "train_physics='warp'"),
    (["--max-steps", "0"], "max_steps=0"),
    (["--smoke", "--envs", "3", "--rows", "multi"], "num_minibatches=2"),  # 3 envs, 2 minibatches
])
def test_table2_bad_flags_raise_before_training(argv, text, no_training, tmp_path):
  with pytest.raises(ValueError, match="accepted|invalid") as e:
    table2.main(argv + ["--runs-dir", str(tmp_path / "r"), "--out", str(tmp_path / "o")])
  assert text in str(e.value)
  assert not os.path.exists(tmp_path / "r")


@pytest.mark.parametrize("argv, text", [
    (["--rows", "multi"], "rows='multi'"),           # a Table II row
    (["--rows", "full,full"], "rows='full,full'"),
])
def test_table3_bad_flags_raise_before_training(argv, text, no_training, tmp_path):
  with pytest.raises(ValueError) as e:
    table3.main(argv + ["--runs-dir", str(tmp_path / "r"), "--out", str(tmp_path / "o")])
  assert text in str(e.value)


@pytest.mark.parametrize("argv, text", [
    (["--seconds", "0"], "seconds=0.0"),
    (["--out", "feet.jpg"], "out='feet.jpg'"),
    (["--difficulty", "2"], "difficulty=2.0"),
    (["--seed", "-1"], "seed=-1"),
    (["--smoke", "--preset", "gpu"], "preset='gpu'"),
])
def test_foot_heights_bad_flags(argv, text, no_training, tmp_path):
  with pytest.raises(ValueError) as e:
    foot_heights.main(argv + ["--runs-dir", str(tmp_path)])
  assert text in str(e.value)


def test_foot_heights_bad_run_flags(no_training, tmp_path):
  (tmp_path / "a").mkdir()
  cases = [(["--run", str(tmp_path / "absent")], "is not one"),
           (["--run", f"x={tmp_path / 'a'}", "--run", f"x={tmp_path / 'a'}"], "distinct labels"),
           (["--run", f"open-loop TG={tmp_path / 'a'}"], "distinct labels"),
           (["--run", f"={tmp_path / 'a'}"], "string pairs"),   # empty label
           (["--smoke", "--run", str(tmp_path / "a")], "smoke=True")]
  for argv, text in cases:
    with pytest.raises(ValueError, match="runs=") as e:
      foot_heights.main(argv + ["--out", str(tmp_path / "f.png")])
    assert text in str(e.value), (argv, str(e.value))


def test_foot_heights_refuses_runs_of_different_grids(tmp_path, monkeypatch):
  """The committed CPU (6 x 6 m) and GPU (12 x 12 m) policies cannot share
  tasks: ValueError before anything is traced."""
  repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

  def refuse(*a, **k):
    raise AssertionError("traced despite different grids")
  monkeypatch.setattr(foot_heights, "trace", refuse)
  with pytest.raises(ValueError, match="runs of one grid"):
    foot_heights.main(["--run", os.path.join(repo, "experiments/results/cpu_default_2026-12-14b"),
                       "--run", os.path.join(repo, "experiments/results/gpu_fast_2026-12-14"),
                       "--out", str(tmp_path / "f.png")])


def test_foot_heights_needs_a_trained_full_run(no_training, tmp_path):
  with pytest.raises(ValueError, match="no trained full run"):
    foot_heights.main(["--runs-dir", str(tmp_path), "--out", str(tmp_path / "f.png"),
                       "--preset", "cpu"])


@pytest.mark.parametrize("argv, text", [
    (["--per-scene", "0"], "per_scene=0"),
    (["--eval-physics", "warp"], "eval_physics='warp'"),
    (["--max-steps", "0"], "max_steps=0"),
])
def test_scene_eval_bad_flags(argv, text, no_training, tmp_path):
  with pytest.raises(ValueError, match=text):
    scene_eval.main([str(tmp_path)] + argv + ["--out", str(tmp_path / "o")])


def test_scene_eval_needs_existing_distinct_run_dirs(no_training, tmp_path):
  with pytest.raises(ValueError, match="existing run directory"):
    scene_eval.main([str(tmp_path / "absent"), "--out", str(tmp_path / "o")])
  (tmp_path / "a" / "run").mkdir(parents=True)
  (tmp_path / "b" / "run").mkdir(parents=True)
  with pytest.raises(ValueError, match="base names"):
    scene_eval.main([str(tmp_path / "a" / "run"), str(tmp_path / "b" / "run"),
                     "--out", str(tmp_path / "o")])


def test_help_documents_every_flag(capsys):
  for main, flags in ((table2.main, ()), (table3.main, ())):
    with pytest.raises(SystemExit):
      main(["--help"])
    out = capsys.readouterr().out
    for flag in ("--preset", "--seeds", "--rows", "--steps", "--envs", "--minutes",
                 "--per-scene", "--max-steps", "--eval-physics", "--runs-dir", "--out",
                 "--smoke", "--train-only", "--quiet"):
      assert flag in out, flag
  with pytest.raises(SystemExit):
    table2.main(["--help"])
  out = capsys.readouterr().out
  assert "flat, rugged, holes, obstacles and stairs" in out and "stairs_up" in out
  with pytest.raises(SystemExit):
    foot_heights.main(["--help"])
  out = capsys.readouterr().out
  for flag in ("--runs-dir", "--preset", "--seed", "--seconds", "--difficulty",
               "--eval-physics", "--out", "--smoke", "--run", "--baseline"):
    assert flag in out, flag
  with pytest.raises(SystemExit):
    scene_eval.main(["--help"])
  out = capsys.readouterr().out
  for flag in ("run_dirs", "--per-scene", "--eval-physics", "--max-steps", "--baseline",
               "--out"):
    assert flag in out, flag


# ----------------------------------------------------------------------------
# Pure pieces


def test_summaries_state_what_the_std_is_over():
  per_seed = [[0.0, 1.0], [0.5, 0.5]]     # seed means 0.5 and 0.5
  m = tables.summarize_metric(per_seed)
  assert m["mean"] == 0.5 and m["std_seeds"] == 0.0 and m["n_seeds"] == 2
  assert m["std_episodes"] == pytest.approx(np.std([0.0, 1.0, 0.5, 0.5]))
  eps = [{s: {"tcr": [i / 10, i / 10]} for i, s in enumerate(SCENES)},
         {s: {"tcr": [0.0, 0.0]} for s in SCENES}]
  row = tables.summarize_row(eps)
  assert row["maze"]["mean"] == 0.0 and row["continuous"]["mean"] == pytest.approx(0.35)
  assert row["mean"]["seed_means"] == pytest.approx([0.35, 0.0])
  assert row["mean"]["std_seeds"] == pytest.approx(0.175)


def test_episodes_store_each_fall_test_and_the_outcomes_name_them():
  from mjx_loco import env as nav_env
  assert tables.FALL_CAUSES == nav_env.FALL_CAUSES   # tables.py keeps jax unimported
  assert all(f"fall_{c}" in tables.EPISODE_FIELDS and f"fall_{c}" in tables.SUMMARY_FIELDS
             for c in tables.FALL_CAUSES)
  # 2 episodes per scene: one a shin fall, one a success
  eps = {s: {f: [0.0, 0.0] for f in tables.EPISODE_FIELDS} for s in SCENES}
  for s in SCENES:
    eps[s]["fall"] = eps[s]["fall_shin"] = [1.0, 0.0]
    eps[s]["success"] = [0.0, 1.0]
  row = {"summary": scene_eval.summarize(eps), "eval_wall_s": 1.0, "max_steps": 10}
  md = scene_eval.markdown({"p": row})
  assert "fall 50% (by test: trunk 0%, tilt 0%, height 0%, shin 50%, obstacle 0%)" in md
  text = tables.outcome_text(dict(row, name="p"))
  assert "fall 0.50 (by test: trunk 0.00, tilt 0.00, height 0.00, shin 0.50" in text
  # a row summarised before the tests were stored: no breakdown, no error
  old = dict(row, name="p", summary={k: v for k, v in row["summary"].items()
                                     if not k.startswith("fall_")})
  assert "by test" not in tables.outcome_text(old)


def test_pmtg_improvement_and_markdown():
  full = {c: {"mean": 0.6, "std_seeds": 0.1} for c in tables.COLUMNS}
  reactive = {c: {"mean": 0.3, "std_seeds": 0.0} for c in tables.COLUMNS}
  reactive["maze"] = {"mean": 0.0, "std_seeds": 0.0}
  reactive["cliff"] = {"mean": 0.4, "std_seeds": 0.0}
  imp = tables.improvement_range(full, reactive)
  assert imp["per_scene"]["maze"] is None and imp["undefined"] == ["maze"]
  assert imp["min"] == pytest.approx(50.0) and imp["max"] == pytest.approx(100.0)
  assert imp["mean_column"] == pytest.approx(100.0)
  md = tables.markdown_table(["full", "reactive"], [full, reactive]).splitlines()
  assert md[0] == "| policy | " + " | ".join(SCENES) + " | mean |"
  assert md[2].startswith("| full | **0.60 ± 0.10** |") and "**" not in md[3]


# ----------------------------------------------------------------------------
# Smoke runs, end to end


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
  d = tmp_path_factory.mktemp("tables")
  runs = d / "runs"
  t2 = table2.main(_smoke_args(runs, d / "t2", "flat,multi"))
  t2_mtimes = _mtimes(runs)
  t3 = table3.main(_smoke_args(runs, d / "t3", "full,blind"))
  feet = foot_heights.main(["--smoke", "--runs-dir", str(runs), "--out", str(d / "feet.png")])
  return dict(dir=d, runs=runs, t2=t2, t3=t3, feet=feet, t2_mtimes=t2_mtimes)


def _check_outputs(out, results, names, per_scene):
  md = open(os.path.join(out, "table.md")).read()
  header = next(l for l in md.splitlines() if l.startswith("| policy |"))
  assert header == "| policy | " + " | ".join(SCENES) + " | mean |"
  for name in names:
    line = next(l for l in md.splitlines() if l.startswith(f"| {name} |"))
    assert line.count("±") == len(SCENES) + 1
  on_disk = json.load(open(os.path.join(out, "results.json")))
  assert on_disk["rows"].keys() == results["rows"].keys()
  st = on_disk["stamp"]
  for key in ("revision", "seeds", "device_kind", "command", "argv", "date",
              "train_wall_s_per_row"):
    assert key in st, key
  assert st["seeds"] == [0] and st["device_kind"] == "cpu" and "--smoke" in st["argv"]
  assert st["revision"] == tables.git_revision()
  for rid, row in on_disk["rows"].items():
    assert set(st["train_wall_s_per_row"][rid]) == {"this_call_s", "total_s"}
    eps = row["seeds"]["0"]["episodes"]
    assert list(eps) == list(SCENES)
    for s in SCENES:
      for field in tables.EPISODE_FIELDS:
        assert len(eps[s][field]) == per_scene, (rid, s, field)
      tcr = np.asarray(eps[s]["tcr"])
      assert np.all((tcr >= 0) & (tcr <= 1))
      # each fall has at least one fall test that fired, and a test fires on falls only
      fall = np.asarray(eps[s]["fall"])
      causes = np.stack([eps[s][f"fall_{c}"] for c in tables.FALL_CAUSES])
      assert np.all(causes.max(axis=0) <= fall) and np.all(fall <= causes.sum(axis=0))
      assert np.all(np.asarray(eps[s]["length"]) <= tables.SMOKE_MAX_STEPS)
      assert row["summary"]["tcr"][s]["mean"] == pytest.approx(tcr.mean())
      assert row["summary"]["tcr"][s]["std_episodes"] == pytest.approx(tcr.std())
    for field in ("fall", "timeout", "success"):
      pooled = np.concatenate([eps[s][field] for s in SCENES])
      assert row["summary"][field]["mean"]["mean"] == pytest.approx(pooled.mean()), field
    assert tables.outcome_text(row) in md and "(by test: trunk" in tables.outcome_text(row)
    assert f"({len(SCENES) * per_scene} episodes)" in tables.outcome_text(row)
  assert "Evaluation wall time per row" in md
  from PIL import Image
  with Image.open(os.path.join(out, "heatmap.png")) as im:
    rgb = np.asarray(im.convert("RGB"))
  assert rgb.shape[0] > 200 and rgb.shape[1] > 600
  assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 20   # text and shaded cells
  return md, on_disk


def test_table2_writes_table_heatmap_and_raw_results(smoke):
  out = smoke["dir"] / "t2"
  md, res = _check_outputs(out, smoke["t2"], ["flat only", "multi-task (ours)"],
                           tables.SMOKE_PER_SCENE)
  assert set(res["rows"]) == {"single_family-flat", "full"}
  for row in res["rows"].values():
    s0 = row["seeds"]["0"]
    assert s0["action"] == "trained" and s0["finished"] and s0["source"] == "computed"
    assert s0["train_wall_s_this_call"] > 0 and s0["physics"]["physics_dt"] == 0.002
  assert "narrowed" in md   # the scenes' office sizes on the 6 x 6 m grid


def test_same_setup_same_seed_same_result(smoke):
  # On the cpu preset the multi-task mix is the flat family alone: the flat
  # and multi rows train the same setup with the same seed, in separate run
  # directories; their policies and scene episodes are identical.
  rows = smoke["t2"]["rows"]
  a, b = rows["single_family-flat"]["seeds"]["0"], rows["full"]["seeds"]["0"]
  assert a["run_dir"] != b["run_dir"]
  for s in SCENES:
    for field in tables.EPISODE_FIELDS:
      assert a["episodes"][s][field] == b["episodes"][s][field], (s, field)


def test_table3_reuses_the_multi_task_runs(smoke):
  out = smoke["dir"] / "t3"
  md, res = _check_outputs(out, smoke["t3"], ["full (PMTG + LiDAR, multi-task)",
                                              "no LiDAR (blind)"], tables.SMOKE_PER_SCENE)
  full, blind = res["rows"]["full"]["seeds"]["0"], res["rows"]["blind"]["seeds"]["0"]
  assert full["run_dir"] == smoke["t2"]["rows"]["full"]["seeds"]["0"]["run_dir"]
  assert full["action"] == "reused" and full["train_wall_s_this_call"] == 0.0
  assert full["source"] == "cached" and full["train_calls"] == 1
  assert full["episodes"] == smoke["t2"]["rows"]["full"]["seeds"]["0"]["episodes"]
  assert blind["action"] == "trained" and blind["source"] == "computed"
  # the runs Table II wrote were not touched by Table III (but for new scene_eval files)
  for path, mtime in smoke["t2_mtimes"].items():
    assert os.path.getmtime(path) == mtime, path
  assert "## Action smoothness" in md
  line = next(l for l in md.split("## Action smoothness")[1].splitlines()
              if l.startswith("| no LiDAR (blind) |"))
  assert line.count("±") == len(SCENES) + 1
  da = np.asarray(blind["episodes"]["maze"]["mean_abs_action_change"])
  assert np.all(np.isfinite(da)) and np.all(da > 0)
  assert "pmtg_vs_reactive" not in res   # no reactive row here


def test_a_second_invocation_reuses_everything(smoke, no_training):
  # no_training: train.train and train.load_policy refuse to run
  before = _mtimes(smoke["runs"])
  out = smoke["dir"] / "t2_again"
  again = table2.main(_smoke_args(smoke["runs"], out, "flat,multi"))
  assert _mtimes(smoke["runs"]) == before
  for rid, row in again["rows"].items():
    s0 = row["seeds"]["0"]
    assert s0["action"] == "reused" and s0["train_wall_s_this_call"] == 0.0
    assert s0["source"] == "cached" and s0["train_calls"] == 1
    assert s0["train_wall_s_total"] == smoke["t2"]["rows"][rid]["seeds"]["0"]["train_wall_s_total"]
    assert s0["episodes"] == smoke["t2"]["rows"][rid]["seeds"]["0"]["episodes"]
  assert again["stamp"]["train_wall_s_per_row"]["full"]["this_call_s"] == 0.0


def test_a_runs_dir_of_another_configuration_is_refused(smoke, no_training, tmp_path):
  # the smoke runs are not cpu-preset runs: refused before anything compiles
  with pytest.raises(ValueError, match="another configuration"):
    table3.main(["--preset", "cpu", "--rows", "full", "--runs-dir", str(smoke["runs"]),
                 "--out", str(tmp_path)])


def test_foot_heights_figure_and_traces(smoke):
  res = smoke["feet"]
  png = smoke["dir"] / "feet.png"
  from PIL import Image
  with Image.open(png) as im:
    rgb = np.asarray(im.convert("RGB"))
  assert rgb.shape[0] > 200 and len(np.unique(rgb.reshape(-1, 3), axis=0)) > 20
  saved = json.load(open(smoke["dir"] / "feet.json"))
  assert list(saved["traces"]) == ["PMTG (full)"]   # no reactive run in this directory
  assert saved["title"] == "Foot heights (toe above terrain): PMTG (full) (smoke: toy run)"
  assert saved["stamp"]["revision"] == tables.git_revision()
  for ter in foot_heights.TERRAINS:
    tr = saved["traces"]["PMTG (full)"][ter]
    h = np.asarray(tr["foot_heights"])
    assert h.shape == (tr["steps"], 4) and 1 <= tr["steps"] <= 10
    assert np.all(np.isfinite(h)) and np.all(np.abs(h) < 0.5)
    assert tr["outcome"] in foot_heights.OUTCOMES + ("running",)
  assert res["runs"]["PMTG (full)"]["run_dir"].endswith("full_seed0")


def test_foot_heights_of_named_runs_with_the_tg_baseline(smoke, tmp_path):
  """``--run LABEL=DIR`` traces any run directory: the smoke's full run under
  another label gives the same traces as through --runs-dir (same tasks, key,
  env); ``--baseline`` adds the open-loop TG on those tasks."""
  full = str(smoke["runs"] / "full_seed0")
  res = foot_heights.main(["--run", f"mine={full}", "--baseline", "--preset", "cpu",
                           "--seconds", str(foot_heights.SMOKE_SECONDS),
                           "--out", str(tmp_path / "f.png")])
  assert list(res["traces"]) == ["mine", foot_heights.BASELINE]
  assert res["title"] == "Foot heights (toe above terrain): mine vs open-loop TG"
  assert res["traces"]["mine"] == smoke["feet"]["traces"]["PMTG (full)"]
  assert res["runs"]["mine"]["run_dir"] == full
  assert (tmp_path / "f.png").stat().st_size > 0 and (tmp_path / "f.json").exists()
  for ter in foot_heights.TERRAINS:
    tg = res["traces"][foot_heights.BASELINE][ter]
    h = np.asarray(tg["foot_heights"])
    assert h.shape == (tg["steps"], 4) and np.all(np.isfinite(h))
    assert tg["foot_heights"] != res["traces"]["mine"][ter]["foot_heights"]


def test_scene_eval_of_a_table_run_reproduces_its_table_episodes(smoke, tmp_path):
  """``scene_eval`` on Table II's multi-task run: the same tasks, key, step
  cap and physics as the table's evaluation, so the same episodes; the
  open-loop TG row beside it on the same tasks."""
  full = smoke["t2"]["rows"]["full"]["seeds"]["0"]
  out = tmp_path / "se"
  rep = scene_eval.main([full["run_dir"], "--per-scene", str(tables.SMOKE_PER_SCENE),
                         "--max-steps", str(tables.SMOKE_MAX_STEPS), "--eval-physics", "run",
                         "--baseline", "--out", str(out)])
  name = os.path.basename(full["run_dir"])
  assert list(rep["rows"]) == [name, scene_eval.BASELINE]
  row = rep["rows"][name]
  assert row["episodes"] == full["episodes"]
  tg = rep["rows"][scene_eval.BASELINE]
  for s in SCENES:
    assert len(tg["episodes"][s]["tcr"]) == tables.SMOKE_PER_SCENE
    assert row["summary"]["tcr"][s]["std_episodes"] == pytest.approx(
        np.std(row["episodes"][s]["tcr"]))
  assert tg["episodes"] != row["episodes"]
  md = open(out / "table.md").read()
  for n in (name, scene_eval.BASELINE):
    line = next(l for l in md.splitlines() if l.startswith(f"| {n} |"))
    assert line.count("±") == len(SCENES) + 1
    assert f"- {n}: {len(SCENES) * tables.SMOKE_PER_SCENE} episodes" in md
  on_disk = json.load(open(out / "results.json"))
  assert on_disk["rows"][name]["episodes"] == full["episodes"]
  assert on_disk["stamp"]["revision"] == tables.git_revision()
  assert on_disk["stamp"]["per_scene"] == tables.SMOKE_PER_SCENE


def test_train_physics_reaches_the_run_config():
  """--train-physics fast: the runs train at 500 Hz; the scenes' evaluation
  keeps its own physics (eval_physics)."""
  row = tables.Row("r", "full")
  assert tables.run_config("gpu", row, 0).env.physics.physics_dt == 0.001
  fast = tables.run_config("gpu", row, 0, physics="fast")
  assert fast.env.physics.physics_dt == 0.002 and fast.env.physics.action_repeat == 5
  args = table3.make_parser().parse_args(["--train-physics", "fast", "--rows", "full"])
  exp = tables.config_from_args(args, table3.TABLE, table3.rows())
  assert exp.train_physics == "fast" and exp.eval_physics == "paper"
  assert tables.exp_run_config(exp, exp.rows[0], 0).env.physics.physics_dt == 0.002


def test_runs_differing_only_in_seed_share_one_trainer(smoke):
  # Configurations that differ only in the seed share one env and trainer
  # (train.cached_run): nothing is traced again for a second seed.
  from mjx_loco import train
  cfgs = [tables.run_config("cpu", tables.Row("r", "full"), s, smoke=True) for s in (5, 6)]
  a, b = (train.cached_run(c) for c in cfgs)
  assert a is not b and a.cfg.seed == 5 and b.cfg.seed == 6
  assert a.trainer is b.trainer and a.policy is b.policy
  blind = tables.run_config("cpu", tables.Row("b", "blind"), 5, smoke=True)
  assert train._compiled_key(blind) != train._compiled_key(cfgs[0])
