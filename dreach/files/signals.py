"""Signals as a stop: SIGINT, SIGTERM and SIGHUP become :class:`Interrupted` (exit code 128 + the
signal), or, inside a :class:`StopFlag`, a request the closed loop reads between cycles.
"""

from __future__ import annotations

import signal
import threading


class Interrupted(BaseException):
    """A stop asked by a signal (SIGINT, SIGTERM, SIGHUP); ``exit_code`` is 128 + its number.

    Not a KeyboardInterrupt, so that no layer between the signal and :func:`dreach.cli.main`
    (typer turns KeyboardInterrupt into a silent exit 130) swallows which signal it was.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.exit_code = 128 + signum


class StopFlag:
    """Turns SIGINT/SIGTERM/SIGHUP into a request the closed loop reads between cycles.

    Inside ``with StopFlag() as stop:`` the first signal only sets ``stop.signum`` (the loop ends
    after the current cycle and writes a checkpoint); a second one raises :class:`Interrupted`.
    Outside, :func:`install_signal_handlers` makes every one of them raise at once.
    """

    SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict = {}

    def __bool__(self) -> bool:
        return self.signum is not None

    def _handler(self, signum, frame) -> None:
        if self.signum is not None:
            raise Interrupted(signum)
        self.signum = signum

    def __enter__(self) -> StopFlag:
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                if hasattr(signal, name):
                    sig = getattr(signal, name)
                    self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


def _raise_interrupted(signum, frame) -> None:
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """SIGTERM and SIGHUP raise :class:`Interrupted` like SIGINT (so ``finally`` blocks run)."""
    for name in StopFlag.SIGNALS:
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), _raise_interrupted)
