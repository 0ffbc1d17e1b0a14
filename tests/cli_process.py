"""Running the real ``swingfree`` command line in a child process, as a user's shell would."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

#: ``swingfree`` as a child whose Ctrl-C (SIGINT) acts as in a terminal, however this process was started:
#: a shell starts background jobs with SIGINT ignored, an ignored signal stays ignored across exec, and
#: Python then installs no KeyboardInterrupt handler; a test that sends SIGINT must not depend on that.
CLI_AS_IN_A_TERMINAL = [
    sys.executable,
    "-c",
    "import signal, sys; signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT]); "
    "signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from app.cli import main; sys.exit(main(sys.argv[1:]))",
]


def run_cli(
    *args: str, cwd: Path, timeout: float = 120, env: Mapping[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    """``swingfree ARGS`` (as ``python -m app.cli``) in ``cwd``; captures stdout and stderr as text. ``env``:
    variables set on top of this process's environment."""
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
        check=False,
        env=None if env is None else {**os.environ, **env},
    )


def run_cli_in_process(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``swingfree ARGS`` through ``app.cli.main`` in this process, in ``cwd``: the same parsing, checks and
    messages as ``run_cli`` without an interpreter's start-up (1-2 s a call). For the loops over many bad
    inputs; each test that uses it still runs its command once through ``run_cli``, as a shell would."""
    import contextlib
    import io

    from app.cli import main

    out, err = io.StringIO(), io.StringIO()
    before = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(args))
            except SystemExit as exc:  # argparse's own errors
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(before)
    return subprocess.CompletedProcess(["swingfree", *args], code, out.getvalue(), err.getvalue())
