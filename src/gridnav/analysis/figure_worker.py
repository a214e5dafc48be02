"""The second process of ``gridnav.analysis.plots.Renderer``: draws the named figures of a run.

    python -m gridnav.analysis.figure_worker

imports what drawing needs, then reads one job from stdin, a JSON line
``{"run": RUN_DIR, "out": OUT_DIR, "names": [NAME, ...]}``, and prints
``{name: [png, svg] or null}`` as JSON on stdout. Stdin closed with no job ends it quietly. A
problem with the run folder is one line on stderr and exit status 2, which the renderer raises
as the ``ValueError`` it is.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the renderer's to handle
    parent = os.getppid()
    # Everything the figures import, before the job comes: the renderer may start this process
    # long before the run is there to draw (gridnav.analysis.plots.spawn_worker).
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.backends.backend_svg  # noqa: F401
    import matplotlib.figure  # noqa: F401

    # No JAX: no figure needs it (the run's world and its reward note come from
    # gridnav.world.config), and its import took seconds of a core the study was training on.
    from gridnav.analysis.plots.render import _draw
    from gridnav.analysis.stats import load_run, preload_arrow

    preload_arrow()

    line = sys.stdin.readline()
    if not line.strip():
        return 0
    job, drawn = json.loads(line), {}
    try:
        run = load_run(job["run"])
        for name in job["names"]:
            if os.getppid() != parent:  # the renderer was killed: nobody wants these figures
                return 1
            drawn[name] = _draw(name, Path(job["out"]), None, run)
    except ValueError as err:
        print(err, file=sys.stderr)
        return 2
    print(json.dumps({n: None if p is None else [str(x) for x in p] for n, p in drawn.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
