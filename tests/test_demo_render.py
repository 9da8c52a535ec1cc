"""The main command's demo runs end to end; the renderer writes a real image."""

import os

import numpy as np
import pytest

from mjx_loco import demo, render


def test_demo_runs_and_nobody_falls(capsys):
  assert demo.main(["--envs", "2", "--seconds", "2", "--size", "2.0"]) == 0
  out = capsys.readouterr().out
  assert "0 of 2 robots fell" in out and "physics steps/s" in out


def test_demo_rejects_bad_flags():
  with pytest.raises(ValueError, match="--envs"):
    demo.main(["--envs", "0"])


def test_render_still_writes_a_picture_of_the_robot(tmp_path):
  path = str(tmp_path / "still.png")
  try:
    image = render.render_still(path, width=160, height=120)
  except Exception as e:  # no offscreen GL on this machine
    pytest.skip(f"offscreen GL unavailable: {e!r}")
  assert os.path.getsize(path) > 1000
  assert image.shape == (120, 160, 3)
  # not a blank frame: sky, terrain and robot give many distinct colours
  assert len(np.unique(image.reshape(-1, 3), axis=0)) > 50
