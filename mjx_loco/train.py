"""``python -m mjx_loco.train``: the project's main job.

NOT YET TRAINING. PPO training (issue 7) has not landed: until it does, this
command says so and runs the physics demo (``mjx_loco.demo``) on its CPU
default instead -- a batch of robots holding the standing pose, each on its
own heightfield, stepped in MJX -- so the main command does real work and
reports real throughput. Every flag is passed to the demo (see ``--help``).
"""

import sys

from mjx_loco import demo

BANNER = ("mjx_loco.train: PPO training is NOT IMPLEMENTED YET (issue 7). "
          "Running the MJX physics demo instead (python -m mjx_loco.demo).")


def main(argv=None):
  print(BANNER, file=sys.stderr, flush=True)
  return demo.main(argv)


if __name__ == "__main__":
  raise SystemExit(main())
