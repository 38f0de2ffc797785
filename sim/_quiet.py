"""Importing pybullet without its build-time line on stderr."""

from __future__ import annotations

import os
import sys


def import_pybullet_muted() -> None:
    """Import pybullet with the process's stderr (file descriptor 2) sent to /dev/null.

    pybullet prints "pybullet build time: ..." from C when it is first imported; a command-line
    error or a progress bar should not come after that noise.  Nothing happens if pybullet is
    imported already or missing (the run reports a missing pybullet itself).
    """
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    devnull = os.open(os.devnull, os.O_WRONLY)
    saved = os.dup(2)
    os.dup2(devnull, 2)
    try:
        import pybullet  # noqa: F401 - imported once here, muted
    except ImportError:
        pass
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
