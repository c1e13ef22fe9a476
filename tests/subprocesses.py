"""Starting the ``autotune`` processes that tests interrupt."""

from __future__ import annotations

import signal


def default_sigint() -> None:
    """``preexec_fn`` of a child that a test sends SIGINT: give it the default SIGINT disposition, as a user's
    foreground command has. A process started with SIGINT ignored (``nohup cmd &`` from a shell without job
    control) passes that on to its children, and Python then installs no KeyboardInterrupt handler: such a child
    ignores the test's SIGINT and runs to its end (measured: exit 0 after SIGINT). Then the test would judge how
    the suite was launched, not the program. (Whether this is what failed the Ctrl-C tests twice in loaded local
    runs is not shown: unfixed, they passed under nohup here.)"""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
