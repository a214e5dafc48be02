"""Drawing a run's figures: the names in report order (``FIGURES``), one figure in the house
style (:func:`_draw`) and the :class:`Renderer` that draws some of them in a second process
(:func:`spawn_worker`, ``gridnav.analysis.figure_worker``) while the caller computes the rest."""

from __future__ import annotations

from pathlib import Path

from gridnav.analysis.plots.evaluation import fig4_smoothness, fig5_success_length
from gridnav.analysis.plots.paths import fig1_environment, fig2_paths, fig2b_visitation
from gridnav.analysis.plots.style import STYLE
from gridnav.analysis.plots.training import (
    fig3_collisions,
    fig3b_learning_curve,
    fig6_returns,
    fig7_training,
)
from gridnav.analysis.stats import Run, load_run, summarise, turn_aware_view

FIGURES = (
    "fig1_environment",
    "fig2_paths",
    "fig2b_visitation",
    "fig3_collisions",
    "fig3b_learning_curve",
    "fig4_smoothness",
    "fig5_success_length",
    "fig6_returns",
)
"""The figure names, in report order; each is written as NAME.png and NAME.svg."""

_DRAWERS = {
    "fig1_environment": fig1_environment,
    "fig2_paths": fig2_paths,
    "fig2b_visitation": fig2b_visitation,
    "fig3_collisions": fig3_collisions,
    "fig3b_learning_curve": fig3b_learning_curve,
    "fig4_smoothness": fig4_smoothness,
    "fig5_success_length": fig5_success_length,
    "fig6_returns": fig6_returns,
}


_WORKER_FIGURES = (
    "fig7_training",
    "fig2b_visitation",
    "fig2_paths",
)
"""The figures :class:`Renderer`'s second process draws: they read no summary, and take about
as long as the others plus the summary and the CLI's animations, which run here meanwhile
(with the worker started ahead by :func:`spawn_worker`, Figures 1 and 3b draw here too)."""


def _draw(name: str, out_dir: Path, summary, run: Run):
    """One figure (``name`` of ``FIGURES`` or ``fig7_training``) in the house style."""
    import matplotlib

    drawer = fig7_training if name == "fig7_training" else _DRAWERS[name]
    with matplotlib.rc_context(STYLE):
        return drawer(run, out_dir, summary)


class Renderer:
    """Draws a run's figures, some of the summary-free ones in a second process where there is a
    core for it (``gridnav.parallel.workers``).

    The files are those drawn here: PNGs byte for byte, SVGs to their last printed digit.
    (matplotlib's transforms can round a coordinate's last bit one way or the other depending
    on where the process's arrays lie in memory, so two processes, whichever draws, may write
    ``283.641062`` and ``283.641063``; seen drawing Figure 2 in fresh processes, and gone with
    address randomisation off.)

    :meth:`start` sends the run to that process (``gridnav.analysis.figure_worker``, a fresh
    interpreter that reads the run folder itself, so nothing of this process, XLA's threads
    included, is copied into it; ``worker`` is one :func:`spawn_worker` started earlier, else
    :meth:`start` starts it), so its figures draw while the caller computes the summary;
    :meth:`finish` draws the rest here and collects them. With one worker every figure draws
    here, in :meth:`finish`."""

    def __init__(self, run_dir, out_dir, jobs: int | None = None, worker=None):
        from gridnav.parallel import workers

        self.run, self.out_dir = load_run(run_dir), Path(out_dir)
        self.split = workers(2 if jobs is None else jobs) > 1
        self.spare = worker  # a process from spawn_worker, already past its imports
        self.worker = None

    def start(self) -> Renderer:
        import json

        spare, self.spare = self.spare, None
        if not self.split:
            close_worker(spare)  # every figure draws here
            return self
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.worker = spare if spare is not None and spare.poll() is None else spawn_worker(2)
        job = {"run": str(self.run.path), "out": str(self.out_dir), "names": _WORKER_FIGURES}
        try:
            self.worker.stdin.write(json.dumps(job) + "\n")
            self.worker.stdin.flush()  # it reads one line; communicate() closes the pipe
        except BrokenPipeError:
            pass  # it has died: finish() raises its exit status and last words
        return self

    def finish(self, summary=None, aware=None) -> dict[str, list[Path]]:
        """Every figure of ``FIGURES`` (and the training one where the run recorded it) drawn
        into ``out_dir``: name -> [png, svg]. ``aware`` is :func:`turn_aware_view`'s (looked up
        when not given): Figure 4 then shows the turn-aware learners beside the plain ones."""
        try:
            if summary is None:
                summary = summarise(self.run)
            aware = aware or turn_aware_view(self.run)
            runs = {name: (self.run, summary) for name in (*FIGURES, "fig7_training")}
            if aware is not None:
                runs["fig4_smoothness"] = (aware[1], aware[2])
            theirs = _WORKER_FIGURES if self.worker is not None else ()
            drawn = {
                n: _draw(n, self.out_dir, s, r) for n, (r, s) in runs.items() if n not in theirs
            }
            if self.worker is not None:
                drawn.update(self._collect())
        finally:
            self.close()
        return {name: drawn[name] for name in runs if drawn[name] is not None}

    def _collect(self) -> dict:
        import json

        out, err = self.worker.communicate()
        status, self.worker = self.worker.returncode, None
        if status == 2:  # a problem with the run folder, said in one line
            raise ValueError(err.strip())
        if status != 0:
            last = err.strip().splitlines()[-1] if err.strip() else "no message"
            raise RuntimeError(f"figure worker: exited with status {status} ({last})")
        return {n: None if p is None else [Path(x) for x in p] for n, p in json.loads(out).items()}

    def close(self) -> None:
        """Stop the second process if it still runs (its figures are then not collected)."""
        close_worker(self.worker)
        close_worker(self.spare)
        self.worker = self.spare = None


def spawn_worker(jobs: int | None = None):
    """The figure worker (``gridnav.analysis.figure_worker``) started ahead of its job, or None
    where one worker runs (``gridnav.parallel.workers`` of ``jobs``, default 2): it imports
    matplotlib and the analysis modules (not JAX), then waits for :class:`Renderer` to send the run.
    Started while a study trains, its imports use the core that the study's single-threaded
    start leaves free, not the report's time. :func:`close_worker` stops one that got no job."""
    import os
    import subprocess
    import sys

    import gridnav
    from gridnav.parallel import workers

    if workers(2 if jobs is None else jobs) < 2:
        return None
    env = dict(os.environ)  # the same gridnav, however this process found it
    root = Path(gridnav.__file__).resolve().parents[1]
    if root not in _site_folders():  # ahead of the standard library it could shadow it
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), env.get("PYTHONPATH")) if p)
    return subprocess.Popen(
        [sys.executable, "-m", "gridnav.analysis.figure_worker"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,  # kept from the terminal: errors come back as one line
        text=True,
        env=env,
    )


def close_worker(worker) -> None:
    """Stop a figure worker (one of :func:`spawn_worker`, or None) unless it has exited."""
    if worker is None:
        return
    if worker.poll() is None:
        worker.kill()
    worker.communicate()


def _site_folders() -> set[Path]:
    """The folders installed packages live in (``site``), which a fresh interpreter searches."""
    import site

    folders = [*site.getsitepackages(), site.getusersitepackages()]
    return {Path(f).resolve() for f in folders}


def render_all(run_dir, out_dir, summary=None, aware=None, jobs=None) -> dict[str, list[Path]]:
    """Draw every figure of ``FIGURES`` into ``out_dir``; returns name -> [png, svg].
    ``aware`` is :func:`turn_aware_view`'s (looked up when not given); ``jobs`` caps the worker
    processes (:class:`Renderer`)."""
    return Renderer(run_dir, out_dir, jobs).start().finish(summary, aware)
