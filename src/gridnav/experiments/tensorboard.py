"""Live training curves in TensorBoard: ``gridnav train|reproduce --tensorboard DIR``.

At every chunk boundary each learner writes, into ``DIR/<learner>/``, the mean over its
experiments of every training diagnostic (``<learner>/<name>``, at the env step the chunk
reached) and its progress (episodes done, collisions per episode so far), with tensorboardX (the
``tensorboard`` extra), so ``tensorboard --logdir DIR`` shows a run while it trains. The same
numbers, per experiment, end up in the run folder's ``training.parquet``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np


def check_logdir(logdir) -> Path:
    """``logdir`` made if needed and proven writable, or a ValueError naming it."""
    path = Path(logdir)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as e:
        reason = e.strerror or type(e).__name__
        raise ValueError(
            f"tensorboard: got {str(logdir)!r}, allowed a writable folder ({reason})"
        ) from None
    if not os.access(path, os.W_OK):
        raise ValueError(f"tensorboard: got {str(logdir)!r}, allowed a writable folder")
    return path


class ChunkWriter:
    """One learner's event file; call it at every chunk boundary (``runner.advance``'s
    ``on_chunk``)."""

    def __init__(self, logdir, learner: str):
        try:
            from tensorboardX import SummaryWriter
        except ModuleNotFoundError:
            raise ValueError(
                "tensorboard: needs tensorboardX (gridnav's tensorboard extra)"
            ) from None
        self.learner = learner
        self.writer = SummaryWriter(str(Path(logdir) / learner), flush_secs=5)

    def __call__(self, names, records, episodes_done: int, total: int, collisions: int):
        if len(records):
            step = int(np.median(records[:, 1]))
            for i, name in enumerate(names):
                self.writer.add_scalar(
                    f"{self.learner}/{name}", float(np.mean(records[:, 2 + i])), step
                )
        else:
            step = 0
        self.writer.add_scalar(f"{self.learner}/episodes_done", episodes_done, step)
        if episodes_done:
            self.writer.add_scalar(
                f"{self.learner}/collisions_per_episode", collisions / episodes_done, step
            )
        self.writer.flush()

    def close(self):
        self.writer.close()
