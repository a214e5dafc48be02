"""The second process of ``gridnav.analysis.plots.Renderer``: draws the named figures of a run.

    python -m gridnav.analysis.figure_worker RUN_DIR OUT_DIR NAME [NAME ...]

prints ``{name: [png, svg] or null}`` as JSON on stdout. A problem with the run folder is one
line on stderr and exit status 2, which the renderer raises as the ``ValueError`` it is.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the renderer's to handle
    from gridnav.analysis.plots import _draw
    from gridnav.analysis.stats import load_run

    run_dir, out_dir, *names = argv
    parent, drawn = os.getppid(), {}
    try:
        run = load_run(run_dir)
        for name in names:
            if os.getppid() != parent:  # the renderer was killed: nobody wants these figures
                return 1
            drawn[name] = _draw(name, Path(out_dir), None, run)
    except ValueError as err:
        print(err, file=sys.stderr)
        return 2
    print(json.dumps({n: None if p is None else [str(x) for x in p] for n, p in drawn.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
