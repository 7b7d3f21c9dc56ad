"""Start a CLI process as a terminal starts a foreground job: SIGINT at its default action.

A job started in the background by a non-interactive shell (``make test &``, ``nohup``, a
``( ... &)`` sub-shell) ignores SIGINT, and so does everything it starts: Python then installs
no ``KeyboardInterrupt`` handler, the suite's workers inherit the ignored signal, and a child
they start would ignore the Ctrl-C a test sends it (our CLI rightly keeps an inherited
``SIG_IGN``: that is what ``nohup`` asks for). The tests that send SIGINT model a user at a
terminal, so they start the child with SIGINT restored to its default first.
"""

from __future__ import annotations

import signal
from typing import Any

__all__ = ["FOREGROUND"]


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


#: ``subprocess.Popen`` keyword arguments: the child starts with SIGINT at its default action.
FOREGROUND: dict[str, Any] = {"preexec_fn": _default_sigint}
