"""Errors of the evaluation's worker processes."""


class WorkerDied(ValueError):
    """A worker process of `run_episodes` died (killed, out of memory, crashed) while playing
    a case; the message names the case(s) and how the process ended. (A ValueError, as the
    command line reports those in one line and exits non-zero.)"""
