"""Checkpoint files: one process, and several processes each writing its own."""

import os
import sys

import numpy as np

from mjx_loco import checkpoint

sys.path.insert(0, os.path.dirname(__file__))
from gloo import run_processes  # noqa: E402


def test_round_trip_keeps_the_last_three(tmp_path):
  d = str(tmp_path / "ck")
  assert checkpoint.latest_step(d) is None
  like = {"a": np.zeros(3, np.float32), "empty": np.zeros((0,), np.float32)}
  for step in range(1, 5):
    checkpoint.save(d, step, {"a": np.full(3, step, np.float32), "empty": like["empty"]},
                    {"step": step})
  assert checkpoint.latest_step(d) == 4 and sorted(os.listdir(d)) == ["2", "3", "4"]
  tree, meta = checkpoint.load(d, like)
  np.testing.assert_array_equal(tree["a"], [4, 4, 4])
  assert tree["empty"].shape == (0,)   # zero-size leaves come back from ``like``
  assert meta == {"step": 4} and checkpoint.load_meta(d, 3) == {"step": 3}
  assert checkpoint.process_dir(d) == d   # one process: the directory itself


def test_a_tree_of_another_layout_is_refused(tmp_path):
  """Leaves are stored by position: loading into a tree with an added field
  (or a renamed one of the same shape) raises a ValueError naming the first
  differing leaf, instead of failing inside orbax or misplacing leaves."""
  import pytest
  d = str(tmp_path / "ck")
  tree = {"metrics": {"fall": np.zeros(4, np.float32), "tcr": np.ones(4, np.float32)}}
  checkpoint.save(d, 1, tree, {"step": 1})
  added = {"metrics": dict(tree["metrics"], fall_shin=np.zeros(4, np.float32))}
  with pytest.raises(ValueError, match=r"holds 2 leaves of another layout than the 3.*"
                                       r"leaf 1: stored \"\['metrics'\]\['tcr'\] \(4,\)\""):
    checkpoint.load(d, added)
  renamed = {"metrics": {"fall": tree["metrics"]["fall"], "tcr_new": tree["metrics"]["tcr"]}}
  with pytest.raises(ValueError, match="tcr_new"):
    checkpoint.load(d, renamed)
  with pytest.raises(ValueError, match=r"\(3,\)"):   # same fields, another shape
    checkpoint.load(d, {"metrics": {"fall": np.zeros(4, np.float32),
                                    "tcr": np.zeros(3, np.float32)}})
  # its own layout loads (a Python scalar where an array of the same shape
  # was saved is the same layout), and meta is the caller's
  checkpoint.save(d, 2, dict(tree, eps=np.float32(1e-6)), {"step": 1})
  tree = dict(tree, eps=1e-6)
  restored, meta = checkpoint.load(d, tree)
  np.testing.assert_array_equal(restored["metrics"]["tcr"], 1.0)
  assert meta == {"step": 1}
  # a checkpoint from before layouts were recorded loads unchecked
  checkpoint._check_layout(d, None, added)


PROCESS = r"""
import json, os, sys
import jax
import numpy as np
from mjx_loco import checkpoint
d = checkpoint.process_dir(os.path.join(%(out)r, 'checkpoints'))
for step in range(1, 5):
  checkpoint.save(d, step, {'x': np.full(3, 10 * jax.process_index() + step, np.float32)}, {'step': step})
tree, meta = checkpoint.load(d, {'x': np.zeros(3, np.float32)})
print(json.dumps({'dir': d, 'latest': checkpoint.latest_step(d), 'x': tree['x'].tolist(),
                  'meta': meta}))
"""


def test_each_process_writes_and_reads_its_own_directory(tmp_path):
  """Two processes of a ``jax.distributed`` run (CPU, gloo): process 0 writes
  orbax checkpoints under ``checkpoints/``, process 1 under
  ``checkpoints_process1/``; neither waits for the other, each reads back
  its own latest step, and only the last three steps are kept."""
  got = run_processes(PROCESS % dict(out=str(tmp_path)))
  assert [os.path.basename(g["dir"]) for g in got] == ["checkpoints", "checkpoints_process1"]
  assert [g["latest"] for g in got] == [4, 4]
  assert [g["x"] for g in got] == [[4.0] * 3, [14.0] * 3]
  assert [g["meta"] for g in got] == [{"step": 4}, {"step": 4}]
  for g in got:
    assert sorted(os.listdir(g["dir"])) == ["2", "3", "4"]
  assert os.path.exists(os.path.join(got[0]["dir"], "4", "_CHECKPOINT_METADATA"))  # orbax
  assert os.path.exists(os.path.join(got[1]["dir"], "4", "state.npz"))


def test_a_taken_port_reruns_the_job_other_failures_do_not(monkeypatch):
  import gloo
  import pytest

  class Proc:
    def __init__(self, rc):
      self.returncode = rc

  calls = []

  def fake(outcomes):
    def run_once(script, num_processes, timeout, local_devices):
      rc, err = outcomes[len(calls)]
      calls.append(rc)
      return [Proc(rc), Proc(0)], [('{"i": %d}' % len(calls), err), ('{"i": 0}', "")]
    return run_once

  # grpc's message when another process bound the probed port first
  taken = (-11, "add_port.cc:83] Failed to add port to server: No address added")
  monkeypatch.setattr(gloo, "_run_once", fake([taken, (0, "")]))
  assert gloo.run_processes("pass") == [{"i": 2}, {"i": 0}]
  assert calls == [-11, 0]
  calls.clear()
  monkeypatch.setattr(gloo, "_run_once", fake([(1, "ZeroDivisionError")]))
  with pytest.raises(AssertionError, match="ZeroDivisionError"):
    gloo.run_processes("pass")
  assert calls == [1]
  calls.clear()
  monkeypatch.setattr(gloo, "_run_once", fake([taken] * 3))
  with pytest.raises(AssertionError, match="Failed to add port"):
    gloo.run_processes("pass", attempts=3)
  assert calls == [-11] * 3
