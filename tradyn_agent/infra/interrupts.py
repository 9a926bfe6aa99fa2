"""Stop long jobs cleanly on Ctrl-C (SIGINT) or SIGTERM.

Inside :func:`stop_on_signals` the first SIGINT or SIGTERM only sets a flag: the job checks
:func:`stop_requested` between steps, finishes the current one, writes its checkpoint and raises
:class:`JobInterrupted`, which the CLI turns into one line with the command that resumes and
exit code 130 (SIGINT) or 143 (SIGTERM). A second signal stops at once (``KeyboardInterrupt``).

Nested uses share one flag (a sweep around ``train()``: the inner job stops, and the outer loop
sees the same request). Outside the main thread, where Python cannot install handlers, the
context installs nothing and the flag stays clear.

Example of a loop that stops between items::

    with stop_on_signals():
        for item in todo:
            if stop_requested():
                raise JobInterrupted(stop_signal(), f"stopped after {done} of {len(todo)} items")
            work(item)
"""

from __future__ import annotations

import shlex
import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

__all__ = [
    "EXIT_CODES",
    "JobInterrupted",
    "exit_code",
    "raise_if_stopped",
    "resume_command",
    "stop_on_signals",
    "stop_requested",
    "stop_signal",
]

EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
"""Exit code per signal (128 + signal number, the shell's convention)."""

_SIGNAL_NAMES = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}
_state: dict = {"depth": 0, "signum": None}


class JobInterrupted(KeyboardInterrupt):
    """A long job stopped on a signal after writing its checkpoint.

    A ``KeyboardInterrupt`` so that ``except Exception`` does not swallow it and a script stops as
    on a plain Ctrl-C. ``message`` says where the job stopped and what it kept; ``signum`` is the
    signal that asked for the stop (``exit_code`` the process exit code it maps to).
    """

    def __init__(self, signum: int | None, message: str) -> None:
        super().__init__(message)
        self.signum = int(signum) if signum is not None else int(signal.SIGINT)
        self.message = message

    @property
    def exit_code(self) -> int:
        """130 for SIGINT, 143 for SIGTERM."""
        return exit_code(self.signum)


def exit_code(signum: int) -> int:
    """The process exit code for stopping on ``signum`` (128 + its number)."""
    return 128 + int(signum)


def stop_requested() -> bool:
    """Whether a SIGINT or SIGTERM arrived inside the current :func:`stop_on_signals` block."""
    return _state["signum"] is not None


def stop_signal() -> int | None:
    """The signal number that asked for the stop, or None."""
    return _state["signum"]


def raise_if_stopped(message: str) -> None:
    """Raise :class:`JobInterrupted` with ``message`` if a stop was requested (call after a checkpoint)."""
    if stop_requested():
        raise JobInterrupted(stop_signal(), message)


def _handler(signum: int, frame) -> None:
    if _state["signum"] is not None:
        # The second signal: the user wants out now, checkpoint or not.
        raise KeyboardInterrupt(f"second {_SIGNAL_NAMES.get(signum, signum)}: stopped at once")
    _state["signum"] = signum


@contextmanager
def stop_on_signals(signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Turn ``signals`` into a stop request (:func:`stop_requested`) for the block; restores the
    previous handlers on exit. The outermost block clears the request when it ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    outermost = _state["depth"] == 0
    previous = {s: signal.signal(s, _handler) for s in signals} if outermost else {}
    _state["depth"] += 1
    try:
        yield
    finally:
        _state["depth"] -= 1
        if outermost:
            for s, h in previous.items():
                signal.signal(s, h)
            _state["signum"] = None


def resume_command(argv: Sequence[str], prog: str = "tradyn", add: Sequence[str] = ()) -> str:
    """The shell command that reruns ``prog argv`` with the flags in ``add`` appended (those not
    already in ``argv``), quoted for a POSIX shell."""
    extra = [a for a in add if a not in argv]
    return shlex.join([*shlex.split(prog), *argv, *extra])
