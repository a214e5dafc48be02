"""A run's folders: ``out`` checked before a run starts (new, or finished with the same config),
the work folder beside it where an unfinished run keeps its config and checkpoints (so a rerun
resumes), and the move of the finished work folder into place.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from gridnav import runfolder

RESULT_FILES = runfolder.RUN_FILES


def check_output(
    out: Path, config, config_file: str = "config.json", files=RESULT_FILES, kind: str = "run"
) -> str:
    """``"new"``, or ``"finished"`` for a finished run of the same config; else a ValueError.

    ``config`` is a ``StudyConfig`` (or a suite's config: anything with ``from_dict`` and
    ``diff``), stored as ``config_file`` of a finished folder holding ``files``."""
    out = Path(out)
    try:
        out.resolve(strict=False)
    except (RuntimeError, OSError):  # a symbolic-link loop on the way
        raise ValueError(f"out: {out} goes through a looping symbolic link") from None
    if out.is_symlink() and not out.exists():
        raise ValueError(f"out: {out} is a broken or looping symbolic link")
    if out.exists() and not out.is_dir():
        raise ValueError(f"out: {out} exists and is not a folder; allowed a new or {kind} folder")
    if not out.exists() or not any(out.iterdir()):
        parent = out if out.exists() else _existing_parent(out)
        if not os.access(parent, os.W_OK):
            raise ValueError(f"out: {parent} is not writable")
        return "new"
    cfg_file = out / config_file
    if not (out / "manifest.json").exists() or not cfg_file.exists():
        raise ValueError(
            f"out: {out} is not empty and holds no gridnav {kind}; allowed a new or empty "
            f"folder, or a {kind} folder of the same config"
        )
    try:
        old = type(config).from_dict(json.loads(cfg_file.read_text()))
    except (ValueError, json.JSONDecodeError) as e:
        raise ValueError(f"out: {cfg_file} is not a valid gridnav config ({e})") from None
    differing = old.diff(config)
    if differing:
        raise ValueError(
            f"out: {out} holds a {kind} of a different config (differs in "
            f"{', '.join(differing)}); allowed a new folder"
        )
    missing = [f for f in files if not (out / f).exists()]
    if missing:
        raise ValueError(f"out: {out} is a {kind} folder missing {', '.join(missing)}")
    return "finished"


def _existing_parent(path: Path) -> Path:
    for parent in [path, *path.parents]:
        if parent.exists():
            return parent
    return Path(".")


def work_dir(out: Path) -> Path:
    """Where an unfinished run keeps its config and checkpoints: ``.<name>.partial`` beside it."""
    out = Path(out)
    return out.parent / f".{out.name}.partial"


def prepare_work(work: Path, config, config_file: str = "config.json") -> bool:
    """Create the work folder, or check that it belongs to ``config`` (a ``StudyConfig`` or a
    suite's, stored as ``config_file``); True when resuming."""
    cfg_file = work / config_file
    if work.exists():
        try:
            old = type(config).from_dict(json.loads(cfg_file.read_text()))
        except (OSError, ValueError, json.JSONDecodeError) as e:
            raise ValueError(
                f"out: {work} holds an unfinished run whose config cannot be read ({e}); "
                "delete it to start again"
            ) from None
        differing = old.diff(config)
        if differing:
            raise ValueError(
                f"out: {work} holds an unfinished run of a different config (differs in "
                f"{', '.join(differing)}); rerun with that config to resume, or delete it"
            )
        for stale in [*work.glob("**/.*.tmp")]:
            stale.unlink(missing_ok=True)  # left by a write that was killed midway
        return True
    # Built under another name and renamed into place, so the work folder appears with its
    # config or not at all: a run killed in between left one without, which every rerun refused.
    new = work.with_name(work.name + ".new")
    shutil.rmtree(new, ignore_errors=True)  # left by a run killed while building it
    new.mkdir(parents=True)
    (new / "checkpoints").mkdir()
    runfolder.write_json(new / config_file, config.to_dict())
    os.replace(new, work)
    return False


def first_source(work: Path, source: dict) -> dict:
    """``source`` (``provenance.source_state`` as this process started the run) as the run in
    ``work`` first started: the first start stores it beside the checkpoints and a resumed run
    reads it back, so the manifest names the code the run began with and flags code that
    differs by its end (a resume under other code included)."""
    path = work / "checkpoints" / "source.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):  # a fresh run (or one begun before this was kept)
        path.parent.mkdir(parents=True, exist_ok=True)
        runfolder.write_json(path, source)
        return source


def move_into_place(staging: Path, out: Path) -> None:
    if out.exists():
        out.rmdir()  # check_output allowed only an empty folder here
    os.replace(staging, out)
