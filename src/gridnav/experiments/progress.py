"""The progress bar of a learner's training (episodes done, collisions so far), or of cells
done, or none."""

from __future__ import annotations

import sys


class _NoBar:
    def update_to(self, done, total, collisions):
        pass

    def update(self, n=1):
        pass

    def close(self):
        pass


def progress_bar(name: str, total: int, enabled: bool, position: int = 0):
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    bar = tqdm(
        total=total,
        desc=f"{name:>9}",
        unit="ep",
        dynamic_ncols=True,
        leave=True,
        file=sys.stderr,
        position=position,
    )

    def update_to(done, total_, collisions):
        bar.n = done
        bar.set_postfix(collisions=collisions, refresh=False)
        bar.refresh()

    bar.update_to = update_to
    return bar


def cells_bar(name: str, total: int, enabled: bool, unit: str = "cell"):
    """A bar counting finished cells (``update(1)`` each), or none."""
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=f"{name:>9}", unit=unit, dynamic_ncols=True, file=sys.stderr)
