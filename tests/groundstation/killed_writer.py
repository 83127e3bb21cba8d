"""A writer process killed at a random moment of its writes, for the atomic-file tests."""

import os
import random
import signal
import subprocess
import sys
from pathlib import Path


def kill_during_writes(script: str, path: Path, trials: int, max_writes: int, seed: int):
    """Run ``script`` (``python -c``, argument ``path``) ``trials`` times and SIGKILL it during one
    of its writes: the script prints one byte as each write is about to start, and is killed after
    a random 2..``max_writes`` of them. Yields after each kill, for the caller to check ``path``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    rng = random.Random(seed)
    for _ in range(trials):
        proc = subprocess.Popen([sys.executable, "-c", script, str(path)], stdout=subprocess.PIPE, env=env)
        try:
            wanted = rng.randint(2, max_writes)
            got = proc.stdout.read(wanted)
            assert len(got) == wanted, "writer died early"
            os.kill(proc.pid, signal.SIGKILL)
        finally:
            proc.kill()
            proc.wait(timeout=10)
            proc.stdout.close()
        yield
