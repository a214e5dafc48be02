"""How many jobs gridnav runs at once.

One XLA program, or one matplotlib figure, keeps about one core busy, so work that splits into
independent jobs (a study's learners, a suite's map groups, the two halves of a batch in the
runner, a report's figures) runs one job per core (threads for XLA, which releases the
interpreter; a second process for figures).
``GRIDNAV_WORKERS`` caps it; ``1`` runs everything in turn, in this process.
"""

from __future__ import annotations

import os


def workers(jobs: int) -> int:
    """Jobs run at once: one per CPU core, at most ``jobs`` (``GRIDNAV_WORKERS`` caps it)."""
    given = os.environ.get("GRIDNAV_WORKERS", "")
    count = int(given) if given.isdigit() and int(given) > 0 else (os.cpu_count() or 1)
    return max(1, min(jobs, count))
