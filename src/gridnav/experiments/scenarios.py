"""Two protocols beyond one fixed map: a map that changes, and many maps.

``dynamic``: DQN trains on map A for ``k`` episodes, then on a second solvable map B of the same
size for the remaining ``M - k``. The protocol runs in two phases of the same batched learner
states: phase 2 gets a fresh episode log of ``M - k`` slots and a robot reset to B's start, and
keeps the networks, the optimiser and (unless ``reset_buffer``) the replay buffer. Both variants
continue from the *same* phase-1 states, so they are compared pairwise, experiment by
experiment.

``generalise``: DQN trains on K procedurally generated maps -- a new map drawn at every episode
reset by :class:`~gridnav.world.multimap.MultiMapEnv` (the world layer) -- and its greedy
policy is evaluated on the training maps and on held-out maps from a disjoint seed range.

JAX is imported inside functions only.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gridnav.world.maps import GridMap, generate_map
from gridnav.world.multimap import (  # noqa: F401  (re-exported: the scenarios' API)
    MultiMapEnv,
    MultiMapState,
    select_map,
    stack_params,
    stacked_params,
)

MAP_SIZE = 10
"""Width and height of every scenario map."""
TRAIN_SEED_BASE = 1000
"""Training maps of the generalisation scenario come from seeds [1000, 1000 + K)."""
HELDOUT_SEED_BASE = 900_000
"""Held-out maps come from seeds [900000, 900000 + HELDOUT_COUNT)."""
HELDOUT_COUNT = 200
"""Number of held-out maps."""
SCENARIOS = ("dynamic", "generalise")
DYNAMIC_MAP_SEEDS = (11, 12)
"""Seeds of maps A and B of the dynamic scenario (10x10, start (0, 0), goal (9, 9))."""
LOG_FIELDS = ("returns", "collisions", "lengths", "success")
RECOVERY_WINDOW = 50
"""Episodes after the change over which collisions are summed."""


# ---------------------------------------------------------------------------------------------
# Seeds
# ---------------------------------------------------------------------------------------------


# Phase-2 episode counts after which the greedy policy is checked on the new map.
GREEDY_CHECKS = (1, 2, 4, 8, 16, 32, 64)


def training_seeds(count: int) -> range:
    """Seeds of the ``count`` training maps: ``[TRAIN_SEED_BASE, TRAIN_SEED_BASE + count)``."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count: got {count!r}, allowed an integer >= 1")
    seeds = range(TRAIN_SEED_BASE, TRAIN_SEED_BASE + count)
    check_disjoint(seeds, heldout_seeds())
    return seeds


def heldout_seeds(count: int = HELDOUT_COUNT) -> range:
    """Seeds of the held-out maps: ``[HELDOUT_SEED_BASE, HELDOUT_SEED_BASE + count)``."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count: got {count!r}, allowed an integer >= 1")
    return range(HELDOUT_SEED_BASE, HELDOUT_SEED_BASE + count)


def check_disjoint(train, heldout) -> None:
    """Raise ``ValueError`` if any seed is both a training and a held-out seed."""
    common = sorted(set(train) & set(heldout))
    if common:
        raise ValueError(
            f"seeds: training and held-out seeds overlap at {common[:5]} "
            f"({len(common)} in all); allowed only disjoint ranges"
        )


def scenario_maps(seeds, size: int = MAP_SIZE) -> list[GridMap]:
    """One solvable ``size`` x ``size`` map per seed (start (0, 0), goal in the far corner)."""
    return [generate_map(int(s), size, size) for s in seeds]


# ---------------------------------------------------------------------------------------------
# Phases of training
# ---------------------------------------------------------------------------------------------


def init_states(learner, env_params, experiments: int, episodes: int, seed: int):
    """Batched fresh states, experiment i from ``fold_in(key(seed), i)`` (the runner's)."""
    from gridnav.experiments.runner import init_states as fresh

    return fresh(learner, env_params, experiments, episodes, seed)


def run_phase(learner, state, env_params, chunk_steps: int = 2000, progress=None, **advance):
    """Advance every experiment until its episode log is full (the runner's one chunk loop,
    checkpoints included through ``advance``'s keywords); returns the final state.

    ``state`` is consumed (its buffers may be donated): pass a copy to keep it.
    """
    from gridnav.experiments.runner import advance as run

    return run(learner, state, env_params, chunk_steps, progress, **advance).state


def next_phase(learner, state, env_params, episodes: int, reset_buffer: bool = False):
    """A copy of batched ``state`` ready for a new phase of ``episodes`` episodes on ``env_params``.

    The episode log is fresh, every robot starts an episode on the new map, and the networks,
    the optimiser and the step counter are kept; so is the replay buffer unless ``reset_buffer``
    (then every slot is zeroed and ``size = ptr = 0``). A kept n-step replay marks its newest
    move as an episode's end, so no n-step row sums across the switch.
    """
    import jax
    import jax.numpy as jnp

    from gridnav.agents.episodes import empty_log

    state = jax.tree.map(jnp.copy, state)
    n = state.log.count.shape[0]
    log = jax.vmap(lambda _: empty_log(episodes))(jnp.arange(n))
    keys = jax.vmap(lambda k: jax.random.fold_in(k, 0x5EED))(state.key)
    obs, env_state = jax.vmap(learner.env.reset, in_axes=(0, None))(keys, env_params)
    state = state._replace(log=log, env_state=env_state, obs=obs.reshape(n, -1))
    if getattr(state, "obstacles", None) is not None:  # what a safe learner's sensors read
        state = state._replace(
            obstacles=jnp.broadcast_to(env_params.obstacles, state.obstacles.shape)
        )
    if getattr(state, "felt", None) is not None:  # a new episode starts with no bump felt
        state = state._replace(felt=jnp.zeros_like(state.felt))
    if reset_buffer:
        if not hasattr(state, "buffer"):
            raise ValueError(f"reset_buffer: got True for {learner.name}, which has no buffer")
        state = state._replace(buffer=jax.tree.map(jnp.zeros_like, state.buffer))
    elif getattr(getattr(state, "buffer", None), "done", None) is not None:
        # An n-step replay must not sum across the switch: the episode of the newest stored
        # move ends here (a finished experiment idles mid-episode until its phase is over).
        b = state.buffer
        newest = (b.ptr - 1) % b.done.shape[-1]
        ends = jax.vmap(lambda d, i, k: d.at[i].set(d[i] | (k > 0)))(b.done, newest, b.size)
        state = state._replace(buffer=b._replace(done=ends))
    return state


def greedy_on_maps(learner, state, maps, env, max_steps: int | None = None) -> dict:
    """Greedy rollouts of every experiment on every map: success, moves and SPL, f[N, K].

    ``learner`` must act on ``env`` (a single-map ``GridNavEnv``); only its policy is used, by
    the runner's one greedy evaluation (compiled once for all maps).
    """
    import jax

    from gridnav.experiments.runner import evaluate_greedy

    steps = int(max_steps or 2 * env.width * env.height)
    n = int(np.prod(state.log.count.shape))
    keys = jax.random.split(jax.random.key(0), n)
    success, moves = [], []
    for m in maps:
        g = evaluate_greedy(learner, state, env.make_params(m), keys, steps)
        # Moves up to and including the step that reached the goal (blocked steps not counted).
        first = np.where(g.success, g.reached.argmax(axis=-1), steps - 1)
        moved = np.any(np.diff(g.positions, axis=-2) != 0, axis=-1)
        success.append(g.success)
        moves.append((moved & (np.arange(steps) <= first[:, None])).sum(axis=-1))
    success = np.stack(success, axis=1)
    moves = np.stack(moves, axis=1)
    optimal = np.array([m.optimal_length for m in maps], np.float64)
    spl = np.where(success, optimal / np.maximum(moves, optimal), 0.0)
    return {"success": success, "moves": moves, "spl": spl}


def _ci(x) -> dict:
    from gridnav.analysis.stats import describe

    d = describe(np.asarray(x, np.float64))
    return {"mean": d.mean, "lo": d.mean_lo, "hi": d.mean_hi, "n": d.n}


def _dqn(env, config=None):
    from gridnav.agents.dqn import DQN

    return DQN(env, config)


# ---------------------------------------------------------------------------------------------
# Dynamic: map A, then map B
# ---------------------------------------------------------------------------------------------


def dynamic(
    experiments: int = 20,
    episodes: int = 200,
    change_at: int | None = None,
    seed: int = 0,
    maps: tuple[GridMap, GridMap] | None = None,
    config=None,
    world=None,
    progress=None,
) -> dict:
    """DQN on map A for ``change_at`` episodes, then on map B; keep-buffer and reset-buffer.

    Returns ``{"maps", "change_at", "phase1", "keep", "reset"}``: ``phase1`` the phase-1 episode
    records (``LOG_FIELDS``, f[N, k]); each variant its ``phase2`` records (f[N, M - k]),
    ``collisions`` i32[N, M] (phase 1 then phase 2), ``greedy_b`` (the final greedy policy on B)
    and ``buffer_size_at_start`` (the largest replay size when phase 2 began).
    """
    from gridnav.world.env import GridNavEnv

    change_at = episodes // 2 if change_at is None else change_at
    if isinstance(change_at, bool) or not isinstance(change_at, int) or not change_at >= 1:
        raise ValueError(f"change_at: got {change_at!r}, allowed an integer in [1, episodes - 1]")
    if change_at >= episodes:
        raise ValueError(f"change_at: got {change_at}, allowed an integer in [1, {episodes - 1}]")
    map_a, map_b = maps or tuple(scenario_maps(DYNAMIC_MAP_SEEDS))
    if map_a.obstacles.shape != map_b.obstacles.shape:
        raise ValueError("maps: got maps of different sizes, allowed two maps of the same size")
    from gridnav.world.env import WorldConfig

    world = world or WorldConfig()  # the run's world, its (map-free by default) potential too
    env = GridNavEnv.for_world(map_a, world)
    learner = _dqn(env, config)
    gamma = learner.config.gamma  # the shaping is potential-based for the learner's discount
    params_a = env.make_params(map_a, world, discount=gamma)
    params_b = env.make_params(map_b, world, discount=gamma)
    state = init_states(learner, params_a, experiments, change_at, seed)
    state = run_phase(learner, state, params_a, progress=progress)
    phase1 = {k: np.asarray(getattr(state.log, k)) for k in LOG_FIELDS}
    out = {"maps": (map_a, map_b), "change_at": change_at, "phase1": phase1}
    remaining = episodes - change_at
    for name, reset in (("keep", False), ("reset", True)):
        out[name] = _phase_two(learner, env, state, params_b, map_b, remaining, reset, progress)
        out[name]["collisions"] = np.concatenate(
            [phase1["collisions"], out[name]["phase2"]["collisions"]], axis=1
        )
    return out


def _phase_two(learner, env, state, params_b, map_b, episodes, reset, progress) -> dict:
    """Phase 2 of :func:`dynamic` from the phase-1 ``state`` (kept intact): its records, the
    final greedy policy on B and after which episode counts the greedy path was optimal."""
    s2 = next_phase(learner, state, params_b, episodes, reset_buffer=reset)
    size_at_change = int(np.asarray(s2.buffer.size).max())
    s2 = run_phase(learner, s2, params_b, progress=progress)
    log2 = {k: np.asarray(getattr(s2.log, k)) for k in LOG_FIELDS}
    # The greedy policy after e phase-2 episodes: a run of e episodes from the same state and
    # keys is exactly the first e episodes of the full phase (each experiment freezes at its own
    # e-th episode end).
    optimal_after = {}
    for e in (e for e in GREEDY_CHECKS if e < episodes):
        se = run_phase(
            learner, next_phase(learner, state, params_b, e, reset_buffer=reset), params_b
        )
        g = greedy_on_maps(learner, se, [map_b], env)
        optimal_after[e] = g["success"][:, 0] & (g["spl"][:, 0] >= 1.0)
    final = greedy_on_maps(learner, s2, [map_b], env)
    optimal_after[episodes] = final["success"][:, 0] & (final["spl"][:, 0] >= 1.0)
    return {
        "phase2": log2,
        "greedy_b": final,
        "greedy_optimal_after": optimal_after,
        "buffer_size_at_start": size_at_change,
    }


def greedy_recovery_episodes(optimal_after: dict) -> np.ndarray:
    """f[N]: the first checked phase-2 episode count after which the greedy path on the new map
    is optimal (checks at ``GREEDY_CHECKS`` and at the end); NaN if it never was."""
    counts = sorted(optimal_after)
    hits = np.stack([optimal_after[e] for e in counts], axis=1)
    first = np.asarray(counts, np.float64)[hits.argmax(axis=1)]
    return np.where(hits.any(axis=1), first, np.nan)


def recovery_episodes(lengths, success, optimal: int) -> np.ndarray:
    """f[N]: 1-based phase-2 episode at which a training episode first reached the goal in
    ``optimal`` moves (a proxy for "the greedy path is optimal again"); NaN if never."""
    hit = np.asarray(success) & (np.asarray(lengths) == optimal)
    first = hit.argmax(axis=1).astype(np.float64) + 1
    return np.where(hit.any(axis=1), first, np.nan)


def dynamic_summary(result: dict, window: int = RECOVERY_WINDOW) -> dict:
    """Headline numbers of :func:`dynamic`, mean over experiments with 95 % bootstrap CIs."""
    k = result["change_at"]
    optimal_b = result["maps"][1].optimal_length
    out = {
        "change_at": k,
        "optimal_length_a": result["maps"][0].optimal_length,
        "optimal_length_b": optimal_b,
        "recovery_proxy": "first phase-2 training episode reaching the goal in the optimal "
        "number of steps on B (epsilon-greedy, so a conservative proxy for the greedy path)",
        "greedy_recovery": "first phase-2 episode count in "
        + str(list(GREEDY_CHECKS))
        + " (and the last) after which the greedy path on B is optimal",
    }
    paired = {}
    for name in ("keep", "reset"):
        r = result[name]
        c2 = r["phase2"]["collisions"]
        w = min(window, c2.shape[1])
        rec = recovery_episodes(r["phase2"]["lengths"], r["phase2"]["success"], optimal_b)
        paired[name] = (c2[:, :w].sum(axis=1), rec)
        out[name] = {
            "collisions_last_episode_before": _ci(result["phase1"]["collisions"][:, -1]),
            "collisions_first_episode_after": _ci(c2[:, 0]),
            "collisions_in_window_after": _ci(c2[:, :w].sum(axis=1)),
            "recovery_episodes": _ci(rec),
            "recovered_fraction": float(np.mean(~np.isnan(rec))),
            "greedy_recovery_episodes": _ci(greedy_recovery_episodes(r["greedy_optimal_after"])),
            "greedy_recovered_fraction": float(
                np.mean(~np.isnan(greedy_recovery_episodes(r["greedy_optimal_after"])))
            ),
            "greedy_success_on_b": float(r["greedy_b"]["success"].mean()),
            "greedy_spl_on_b": _ci(r["greedy_b"]["spl"][:, 0]),
            "buffer_size_at_change": r["buffer_size_at_start"],
        }
    out["window"] = w
    # Both variants continue the same phase-1 experiments: paired differences.
    out["reset_minus_keep_collisions_after"] = _ci(paired["reset"][0] - paired["keep"][0])
    out["reset_minus_keep_recovery_episodes"] = _ci(paired["reset"][1] - paired["keep"][1])
    return out


def plot_dynamic(result: dict, path, before: int = 50, after: int = 100) -> Path:
    """Collisions per episode around the change (mean over experiments, 95 % band), as PNG.

    The band is the normal approximation (mean +/- 1.96 SEM), cut at 0.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gridnav.analysis.stats import normal_band

    k = result["change_at"]
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, label in (("keep", "keep buffer"), ("reset", "reset buffer")):
        c = result[name]["collisions"].astype(np.float64)
        lo, hi = max(0, k - before), min(c.shape[1], k + after)
        x = np.arange(lo, hi) + 1
        mean, band_lo, band_hi = normal_band(c[:, lo:hi])
        ax.plot(x, mean, label=label)
        ax.fill_between(x, np.maximum(band_lo, 0.0), band_hi, alpha=0.25)  # counts are >= 0
    ax.axvline(k + 0.5, color="k", ls="--", lw=1, label=f"map change after episode {k}")
    ax.set_xlabel("episode")
    ax.set_ylabel("collisions per episode")
    ax.set_title(f"DQN, map A -> map B (mean over {c.shape[0]} experiments, 95 % band)")
    ax.legend()
    fig.tight_layout()
    from gridnav import runfolder

    path = runfolder.atomic_write(Path(path), lambda f: fig.savefig(f, format="png", dpi=120))
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# Generalisation: many training maps, held-out maps
# ---------------------------------------------------------------------------------------------


def generalise(
    train_maps: int,
    experiments: int = 20,
    episodes: int = 200,
    seed: int = 0,
    heldout: int = HELDOUT_COUNT,
    eval_train_maps: int = 200,
    config=None,
    world=None,
    progress=None,
) -> dict:
    """DQN trained on ``train_maps`` maps (a new one drawn at every reset), evaluated greedily.

    Returns per-experiment success and SPL (f[N]) on (up to ``eval_train_maps`` of) the training
    maps and on ``heldout`` held-out maps.
    """
    from gridnav.world.env import GridNavEnv

    train_seeds, held_seeds = training_seeds(train_maps), heldout_seeds(heldout)
    check_disjoint(train_seeds, held_seeds)
    train = scenario_maps(train_seeds)
    held = scenario_maps(held_seeds)
    env = GridNavEnv(MAP_SIZE, MAP_SIZE)
    learner = _dqn(MultiMapEnv(env), config)
    params = stacked_params(env, train, world, discount=learner.config.gamma)
    state = init_states(learner, params, experiments, episodes, seed)
    state = run_phase(learner, state, params, progress=progress)
    evaluator = _dqn(env, config)
    on_train = greedy_on_maps(evaluator, state, train[:eval_train_maps], env)
    on_held = greedy_on_maps(evaluator, state, held, env)
    return {
        "train_maps": train_maps,
        "train_success": on_train["success"].mean(axis=1),
        "train_spl": on_train["spl"].mean(axis=1),
        "heldout_success": on_held["success"].mean(axis=1),
        "heldout_spl": on_held["spl"].mean(axis=1),
        "train_episode_success": np.asarray(state.log.success).mean(axis=1),
    }


def generalise_summary(result: dict) -> dict:
    """Headline numbers of :func:`generalise` with 95 % bootstrap CIs over experiments."""
    r = result
    return {
        "train_maps": r["train_maps"],
        "train_success": _ci(r["train_success"]),
        "train_spl": _ci(r["train_spl"]),
        "heldout_success": _ci(r["heldout_success"]),
        "heldout_spl": _ci(r["heldout_spl"]),
        "success_gap": _ci(r["train_success"] - r["heldout_success"]),
        "spl_gap": _ci(r["train_spl"] - r["heldout_spl"]),
        "train_episode_success": _ci(r["train_episode_success"]),
    }


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------


def run_scenario(
    name: str,
    out_dir,
    experiments: int = 20,
    episodes: int = 200,
    seed: int = 0,
    progress: bool = False,
    change_at: int | None = None,
    train_maps=(10, 100, 1000),
    world=None,
    config=None,
    study=None,
    ray=None,
) -> dict:
    """Run scenario ``name`` ("dynamic" or "generalise"), write ``<name>.json`` (and for dynamic
    ``dynamic_collisions.png``) and ``manifest.json`` into ``out_dir``; return the headline
    numbers with CIs.

    ``world`` (a ``WorldConfig``, default the default world) sets the reward of every map,
    its potential included; ``config`` is DQN's ``DQNConfig``; ``study`` (a ``StudyConfig``,
    optional) is the resolved config the options gave, recorded with the manifest. With ``ray``
    (a joined Ray), each of generalise's map counts, and dynamic's whole protocol (its second
    phases start from its first), is a Ray task; the numbers are the same."""
    import dataclasses
    import time

    from gridnav import runfolder
    from gridnav.agents.dqn import DQNConfig
    from gridnav.experiments.provenance import source_state
    from gridnav.validation import choice
    from gridnav.world.env import WorldConfig

    choice("scenario", name, SCENARIOS)
    t_start, source = time.perf_counter(), source_state()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = _printer(name) if progress else None
    world = world or WorldConfig()
    meta = {
        "scenario": name,
        "experiments": experiments,
        "episodes": episodes,
        "seed": seed,
        "world": dataclasses.asdict(world),
        "dqn": dataclasses.asdict(config if config is not None else DQNConfig()),
        "oracle": world.oracle,
    }
    if name == "dynamic":
        args = (experiments, episodes, change_at, seed, None, config, world)
        result = _cells(ray, dynamic, {"dynamic": args}, report)["dynamic"]
        headline = {**meta, **dynamic_summary(result)}
        plot_dynamic(result, out / "dynamic_collisions.png")
        headline["figure"] = "dynamic_collisions.png"
    else:
        calls = {
            k: (k, experiments, episodes, seed, HELDOUT_COUNT, 200, config, world)
            for k in train_maps
        }
        results = _cells(ray, generalise, calls, report)
        rows = [generalise_summary(results[k]) for k in train_maps]
        headline = {
            **meta,
            "train_seed_range": [TRAIN_SEED_BASE, TRAIN_SEED_BASE + max(train_maps)],
            "heldout_seed_range": [HELDOUT_SEED_BASE, HELDOUT_SEED_BASE + HELDOUT_COUNT],
            "by_train_maps": rows,
        }
    if progress:
        print()
    runfolder.write_text(out / f"{name}.json", json.dumps(headline, indent=2, default=float) + "\n")
    protocol = (experiments, episodes, seed)
    _write_manifest(out, name, study, world, config, protocol, t_start, source)
    return headline


def _cells(ray, fn, calls: dict, progress) -> dict:
    """``fn(*args)`` for each ``key: args``, here (with ``progress``) or as Ray tasks."""
    if ray is None:
        return {key: fn(*args, progress=progress) for key, args in calls.items()}
    from gridnav.experiments.raycluster import stream

    done = {}
    stream(ray, fn, calls, done.__setitem__)
    return done


def _write_manifest(out: Path, name, study, world, config, protocol, t_start, source) -> None:
    """``manifest.json`` of a scenario: a study's provenance with the resolved config (``study``
    or, without one, DQN in ``world`` with ``config``) at the scenario's ``protocol``
    (experiments, episodes, seed)."""
    import dataclasses

    from gridnav import runfolder
    from gridnav.experiments.config import ProtocolConfig, StudyConfig
    from gridnav.experiments.provenance import manifest

    if study is None:
        algos = {"dqn": config} if config is not None else {}
        study = StudyConfig(methods=("dqn",), world=world, algos=algos)
    study = dataclasses.replace(study, protocol=ProtocolConfig(*protocol), methods=("dqn",))
    provenance = manifest(study, {}, t_start, source)
    provenance["config"] = study.to_dict()
    provenance["scenario"] = name
    runfolder.write_json(out / "manifest.json", provenance)


def _printer(name: str):
    """A progress callback that rewrites one terminal line."""

    def report(done, total, collisions):
        print(f"\r{name}: {done}/{total} episodes, {collisions} collisions", end="", flush=True)

    return report
