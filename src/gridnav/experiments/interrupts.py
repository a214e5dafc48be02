"""Ctrl-C while learners train on threads: waiting on them so the interrupt arrives, the
exception that says the run stopped with its checkpoints saved, and holding the interrupt back
while a finished run is written.
"""

from __future__ import annotations

import threading


class StudyInterrupted(Exception):
    """The study was interrupted; its checkpoints are saved and a rerun resumes (a learner's own
    stop is ``runner.Interrupted``)."""


def results_of(futures, meanwhile=None, ready=None) -> list:
    """Every future's result, in order, waiting in short slices. The OS may hand a Ctrl-C to
    any thread (XLA runs many); Python runs its handler only when the main thread executes
    bytecode, so a main thread blocked in one long ``result()`` would hold the interrupt back
    until training ends. ``meanwhile()`` runs once in between, as soon as the event ``ready``
    is set."""
    from concurrent.futures import FIRST_EXCEPTION, wait

    pending = set(futures)
    while pending:
        done, pending = wait(pending, timeout=0.1, return_when=FIRST_EXCEPTION)
        for f in done:
            if f.exception() is not None:
                raise f.exception()
        if meanwhile is not None and ready.is_set():
            call, meanwhile = meanwhile, None
            call()
    return [f.result() for f in futures]


class finishing:
    """Once the last chunk has run, finish writing the results even if Ctrl-C comes: the
    interrupt is held until the run folder is complete, then the run says it finished (exit 0),
    since stopping there would only throw away a finished run. Only the main thread can
    install a signal handler; elsewhere this does nothing."""

    def __init__(self, log):
        self.log, self.caught, self.previous = log, False, None

    def __enter__(self):
        import signal

        from gridnav.runfolder import hold, mark

        if threading.current_thread() is threading.main_thread():

            def note(signum, frame):
                self.caught = True
                mark("caught")

            self.previous = signal.signal(signal.SIGINT, note)
        hold("trained", "go-write")
        return self

    def __exit__(self, *exc):
        import signal

        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        if self.caught and exc[0] is None:
            self.log("interrupt received after the last chunk: the run is finished and written")
        return False
