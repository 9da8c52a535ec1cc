"""Run one Python script as several processes of a ``jax.distributed`` job
on this CPU (collectives through gloo), as several hosts would run it."""

import json
import os
import socket
import subprocess
import sys


# What a process prints when another process took the free port between our
# probe and the coordinator's bind: then the whole job is run again.
_PORT_TAKEN = ("address already in use", "failed to add port", "could not start grpc server")


def run_processes(script: str, num_processes: int = 2, timeout: float = 600,
                  local_devices: int = 1, attempts: int = 3) -> list:
  """Each process runs ``HEAD`` (gloo, ``jax.distributed.initialize``) then
  ``script``; returns the JSON of each one's last stdout line, by process.
  A port taken by someone else before the coordinator binds it (the probe
  frees it first) reruns the job on a new port, up to ``attempts`` times."""
  for attempt in range(attempts):
    procs, outs = _run_once(script, num_processes, timeout, local_devices)
    failed = [err for p, (_, err) in zip(procs, outs) if p.returncode != 0]
    if failed and attempt + 1 < attempts and any(
        t in err.lower() for err in failed for t in _PORT_TAKEN):
      continue
    for p, (_, err) in zip(procs, outs):
      assert p.returncode == 0, err[-3000:]
    return [json.loads(out.strip().splitlines()[-1]) for out, _ in outs]


def _run_once(script, num_processes, timeout, local_devices):
  with socket.socket() as sock:
    sock.bind(("localhost", 0))
    port = sock.getsockname()[1]
  head = ("import jax\njax.config.update('jax_cpu_collectives_implementation', 'gloo')\n"
          f"jax.distributed.initialize('localhost:{port}', num_processes={num_processes}, "
          "process_id=%d)\n")
  env = dict(os.environ, JAX_PLATFORMS="cpu",
             XLA_FLAGS=f"--xla_force_host_platform_device_count={local_devices}",
             PYTHONPATH=os.pathsep.join([os.path.dirname(os.path.dirname(__file__)),
                                         os.environ.get("PYTHONPATH", "")]))
  procs = [subprocess.Popen([sys.executable, "-c", head % i + script], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
           for i in range(num_processes)]
  outs = [p.communicate(timeout=timeout) for p in procs]
  return procs, outs
