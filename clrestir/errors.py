"""Errors a user can act on: one line, naming the file and the problem."""

from __future__ import annotations


class ClrestirError(Exception):
    """A user-facing error; the CLI prints ``str(err)`` on one line and exits 2."""


class SceneError(ClrestirError):
    """A scene or settings file that cannot be loaded. Message: ``<file>: <problem>``."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class KernelBuildError(ClrestirError):
    """An OpenCL program failed to build. One line: ``message``, the log's first
    error (``file:line:col: error: ...``, the kernels' #line markers name the real
    file) and where the full log was written; ``log`` holds the full build log."""

    def __init__(self, message: str, log: str, log_path=None):
        self.log = log
        self.log_path = log_path
        where = f" (full log: {log_path})" if log_path else ""
        super().__init__(f"{message}: {first_error(log)}{where}")


def first_error(log: str) -> str:
    """The first ``error:`` line of a compiler log, else its first non-empty line."""
    lines = [line.strip() for line in log.splitlines() if line.strip()]
    for line in lines:
        if "error:" in line or "error " in line.lower()[:12]:
            return line
    return lines[0] if lines else "no build log"
