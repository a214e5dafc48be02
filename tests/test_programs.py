"""The on-disk program cache (``experiments.programs``): a loaded program gives the bits a
compile gives, it never keeps a program that XLA's cache handed back, and its keys tell apart
whatever the tracing reads."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gridnav.agents.configs import DQNConfig

# One process per step: JAX decides once per process whether XLA's cache is on.
TRAIN = r"""
import json, sys
import jax
import numpy as np
cache = sys.argv[1]
if cache:
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
from gridnav.agents.registry import learner_classes
from gridnav.experiments import programs, runner
from gridnav.world.env import GridNavEnv
from gridnav.world.maps import paper_map
sys.path.insert(0, sys.argv[3])
from conftest import bits
grid_map = paper_map()
env = GridNavEnv.for_map(grid_map)
out = {}
rows = int(sys.argv[4])
for name in ("dqn", "qlearning"):
    cls, cfg = learner_classes(name)
    learner = cls(env, cfg())
    result = runner.train(learner, env.make_params(grid_map), rows, 6, seed=3, chunk_steps=400)
    leaves = bits(result.state) + [result.lengths, result.collisions, result.eval_success]
    out[name] = [np.asarray(x).tobytes().hex() for x in leaves]
json.dump({"bits": out, "counts": programs.COUNTS}, open(sys.argv[2], "w"))
"""


def _train(tmp_path, cache, tag, rows=4):
    out = tmp_path / f"{tag}.json"
    script = tmp_path / "train.py"
    script.write_text(TRAIN)
    tests = str(Path(__file__).parent)
    call = [sys.executable, str(script), cache, str(out), tests, str(rows)]
    subprocess.run(call, check=True, timeout=600)
    return json.loads(out.read_text())


@pytest.mark.slow
def test_loaded_programs_give_the_compiled_bits_and_xla_hits_are_not_kept(tmp_path):
    plain = _train(tmp_path, "", "plain")  # no cache at all
    assert plain["counts"] == {"loaded": 0, "compiled": 0, "saved": 0}
    cache = str(tmp_path / "xla")
    first = _train(tmp_path, cache, "first")  # both caches empty: compiled and kept
    assert first["counts"]["loaded"] == 0
    assert first["counts"]["saved"] == first["counts"]["compiled"] > 0
    folder = tmp_path / "xla" / "gridnav-programs"
    kept = sorted(p.name for p in folder.iterdir())
    assert len(kept) == first["counts"]["saved"]
    warm = _train(tmp_path, cache, "warm")  # every program loaded, none traced or compiled
    assert warm["counts"] == {"loaded": len(kept), "compiled": 0, "saved": 0}
    # a new shape in a later process: whatever XLA's warm cache hands back to it beforehand
    # (the one-shot options' probe), each program it compiles is kept
    wider = _train(tmp_path, cache, "wider", rows=5)
    assert wider["counts"]["saved"] == wider["counts"]["compiled"] > 0
    for path in folder.iterdir():
        if path.name not in kept:
            path.unlink()
    for path in folder.iterdir():
        path.unlink()
    # XLA's cache alone: JAX hands its programs back, which serialise without their kernels
    again = _train(tmp_path, cache, "again")
    assert again["counts"]["compiled"] == len(kept) and again["counts"]["saved"] == 0
    assert not any(folder.iterdir())
    for run in (first, warm, again):
        assert run["bits"] == plain["bits"]


def _key(obj) -> str:
    from gridnav.experiments import programs

    h = hashlib.sha256()
    programs._feed(h, obj)
    return h.hexdigest()


def test_keys_tell_apart_what_the_tracing_reads():
    base = DQNConfig()
    keys = {
        _key(base),
        _key(dataclasses.replace(base, lr=base.lr * (1 + 1e-12))),  # the last bits of a float
        _key(dataclasses.replace(base, hidden=(32, 33))),
        _key(dataclasses.replace(base, double=not base.double)),
        _key((1, 2)),
        _key([1, 2]),
        _key((1.0, 2)),
        _key(np.zeros(4, np.float32)),
        _key(np.zeros(4, np.float64)),
        _key(np.zeros((2, 2), np.float32)),
        _key(np.eye(2, dtype=np.float32)),
        _key({"a": 1}),
        _key({"a": True}),
    }
    assert len(keys) == 13
    assert _key(DQNConfig()) == _key(base)  # equal inputs, equal keys


def test_what_has_no_exact_fingerprint_is_compiled_as_usual():
    from gridnav.experiments import programs
    from gridnav.world.env import GridNavEnv

    for obj in (lambda x: x, object(), np.array([object()])):
        with pytest.raises(programs.Unkeyable):
            _key(obj)

    env = GridNavEnv()
    from gridnav.agents.dqn import DQN

    class Mine(DQN):  # another class may trace other code from the same env and config
        pass

    with pytest.raises(programs.Unkeyable):
        programs._learner(Mine(env, DQNConfig()))
    assert programs._learner(DQN(env, DQNConfig()))[0] == "gridnav.agents.dqn.DQN"
    with pytest.raises(programs.Unkeyable):
        programs._avals((np.zeros(3), 2.0))  # a Python scalar is traced by value
