"""benchmarks/slim_wheel.py drops the named folders and keeps the rest."""

import os
import sys
import zipfile

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(__file__)), "benchmarks"))

import slim_wheel  # noqa: E402


def _wheel(path):
  record = "pkg/__init__.py,sha256=a,1\npkg/experimental/big.so,sha256=b,9\npkg-1.dist-info/RECORD,,\n"
  with zipfile.ZipFile(path, "w") as z:
    z.writestr("pkg/__init__.py", "x = 1\n")
    z.writestr("pkg/experimental/big.so", b"\0" * 9)
    z.writestr("pkg-1.dist-info/RECORD", record)
  return path


def test_slim_wheel_drops_the_folder_and_its_record_lines(tmp_path):
  src = _wheel(str(tmp_path / "pkg-1-py3-none-any.whl"))
  os.mkdir(tmp_path / "out")
  dst = str(tmp_path / "out" / "pkg-1-py3-none-any.whl")
  counts = slim_wheel.slim_wheel(src, dst, ("pkg/experimental/",))
  assert counts["kept"] == 2 and counts["dropped"] == 1
  with zipfile.ZipFile(dst) as z:
    assert sorted(z.namelist()) == ["pkg-1.dist-info/RECORD", "pkg/__init__.py"]
    assert z.read("pkg/__init__.py") == b"x = 1\n"
    record = z.read("pkg-1.dist-info/RECORD").decode()
  assert "experimental" not in record and "pkg/__init__.py,sha256=a,1" in record


def test_slim_wheel_refuses_a_prefix_that_matches_nothing(tmp_path):
  src = _wheel(str(tmp_path / "pkg-1-py3-none-any.whl"))
  with pytest.raises(ValueError, match="no member"):
    slim_wheel.slim_wheel(src, str(tmp_path / "o.whl"), ("pkg/studio/",))
  with pytest.raises(ValueError, match="none empty"):
    slim_wheel.slim_wheel(src, str(tmp_path / "o.whl"), ("/",))
  # without the '/' it names a member, and there is no member of that name
  with pytest.raises(ValueError, match="no member"):
    slim_wheel.slim_wheel(src, str(tmp_path / "o.whl"), ("pkg/experimental",))
  assert slim_wheel.main([src, str(tmp_path / "o.whl"), "--drop", "nope/"]) == 2


def test_slim_wheel_drops_a_single_member(tmp_path):
  src = _wheel(str(tmp_path / "pkg-1-py3-none-any.whl"))
  dst = str(tmp_path / "o.whl")
  counts = slim_wheel.slim_wheel(src, dst, ("pkg/experimental/big.so",))
  assert counts["dropped"] == 1
  with zipfile.ZipFile(dst) as z:
    assert "pkg/experimental/big.so" not in z.namelist()
    assert "big.so" not in z.read("pkg-1.dist-info/RECORD").decode()
