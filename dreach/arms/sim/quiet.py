"""pybullet without its chatter: it prints its build time, argv and URDF warnings at C level."""

from __future__ import annotations

import contextlib
import os
import sys


@contextlib.contextmanager
def quiet_fds():
    """Silence C-level stdout/stderr for the duration (file descriptors 1 and 2)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def import_pybullet():
    """The pybullet module, imported without its banner on stdout."""
    with quiet_fds():
        # deferred: pybullet prints a banner on stdout when imported; this loads it silenced
        import pybullet
    return pybullet
