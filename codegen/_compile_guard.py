"""One compiler command in a process group of its own, killed whole with its starter.

``python -m capture_ctrl_codegen._compile_guard CC ARGS...`` runs the compiler driver in a
new session; on Linux the kernel sends this guard SIGTERM when the process that started it
dies (``PR_SET_PDEATHSIG``, even after a SIGKILL), and the guard then kills the driver's
whole process group, so that no ``cc1`` or ``as`` outlives a killed build. With ``-pipe``
(``manifest.CFLAGS``) the stages leave no temporary files behind either.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys


def main(argv: list[str]) -> int:
    """Run ``argv`` and return its exit code; kill its process group on SIGTERM or SIGINT."""
    parent = os.getppid()
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    proc = subprocess.Popen(argv, start_new_session=True)

    def stop(signum, _frame) -> None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os._exit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    if os.getppid() != parent:  # the starter died before the death signal was armed
        stop(signal.SIGTERM, None)
    return proc.wait()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))
