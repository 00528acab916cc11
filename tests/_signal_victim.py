"""Run the fiberfill CLI and report each temporary file it creates on a pipe, so that
tests/test_signals.py can send SIGINT or SIGTERM while a given file is being written.

usage: python _signal_victim.py NOTIFY_FD FOLDER fiberfill-args...
"""

import os
import sys
import tempfile

fd, folder = int(sys.argv[1]), os.path.realpath(sys.argv[2])
real_mkstemp = tempfile.mkstemp


def mkstemp(*args, **kwargs):
    made = real_mkstemp(*args, **kwargs)
    if os.path.realpath(os.path.dirname(made[1])) == folder:
        os.write(fd, (os.path.basename(made[1]) + "\n").encode())
    return made


tempfile.mkstemp = mkstemp

from fiberfill.cli import main  # noqa: E402

sys.exit(main(sys.argv[3:]))
