"""What a study checks before it trains: that its training state fits in memory and that its
world rewards no collision or detour (the exact check), with the learners' discounts.
"""

from __future__ import annotations

from gridnav.experiments.config import MAX_STATE_BYTES, StudyConfig


def discount_of(algo_config) -> float | None:
    """A learner config's discount gamma (None for a learner without one, e.g. random)."""
    gamma = getattr(algo_config, "gamma", None)
    return None if gamma is None else float(gamma)


def learner_discounts(config: StudyConfig) -> dict:
    """``{learner: gamma}`` of the study's learners that have a discount."""
    gammas = {name: discount_of(config.algos[name]) for name in config.learners}
    return {name: g for name, g in gammas.items() if g is not None}


def _mlp_params(sizes) -> int:
    """Weights and biases of a dense network with these layer sizes."""
    return sum(a * b + b for a, b in zip(sizes, sizes[1:], strict=False))


def machine_bytes() -> int | None:
    """This machine's physical memory in bytes (None where the OS does not say)."""
    import os

    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit() -> tuple[int, str]:
    """``(bytes, words)``: the most training state a study may need, ``MAX_STATE_BYTES`` or
    this machine's memory if it has less."""
    have = machine_bytes()
    if have is not None and have < MAX_STATE_BYTES:
        return have, f"{have / 1024**3:.1f} GiB, this machine's memory"
    return MAX_STATE_BYTES, f"{MAX_STATE_BYTES / 1024**3:.0f} GiB"


def _learner_state_bytes(algo, obs_size: int, actions: int) -> int:
    """Bytes of one experiment's state of one learner (see :func:`estimate_state_bytes`)."""
    mask = 8 if getattr(algo, "safe", False) else 0  # bool[A] per transition, A <= 8
    hidden = tuple(getattr(algo, "hidden", ()))
    per = 0
    if hasattr(algo, "buffer_size"):  # DQN: obs and next obs, action, reward, flag
        moves = 17 if getattr(algo, "relabel", False) else 0  # two cells and a flag
        moves += 1 if getattr(algo, "n_step", 1) > 1 else 0  # the episode-end flag
        per = algo.buffer_size * ((2 * obs_size + 3) * 4 + mask + moves)
        # online and target networks, Adam's two moments, the gradient (and the greedy
        # policy's moving average where it is kept)
        copies = 5 + (getattr(algo, "greedy_average", 0) > 0)
        per += copies * 4 * _mlp_params((obs_size, *hidden, actions))
    elif hasattr(algo, "n_steps"):  # PPO: the rollout and its copies in the update
        per = algo.n_steps * ((obs_size + 8) * 4 * 4 + mask)
        nets = _mlp_params((obs_size, *hidden, actions)) + _mlp_params((obs_size, *hidden, 1))
        per += 4 * 4 * nets  # parameters, Adam's two moments, the gradient
        # forward and backward activations of one minibatch through both networks
        per += 3 * 4 * 2 * (algo.n_steps // algo.minibatches) * sum(hidden)
    return per


def _largest_learner(config: StudyConfig, obs_size: int) -> tuple[str | None, int]:
    """``(name, bytes)`` of the learner with the largest per-experiment state."""
    best, largest = None, 0
    for name in config.learners:
        per = _learner_state_bytes(config.algos[name], obs_size, config.connectivity)
        if per > largest:
            best, largest = name, per
    return best, largest


def learner_flags(name: str | None, algo) -> str:
    """The options that lower one learner's training state (``--experiments`` first)."""
    for field in ("buffer_size", "n_steps"):
        if algo is not None and hasattr(algo, field):
            return f"--experiments or --{name}.{field} (now {getattr(algo, field)})"
    return "--experiments or --episodes"


def lowering_flags(config: StudyConfig, obs_size: int) -> str:
    """The options that lower a study's training state, its largest learner's first."""
    name, _ = _largest_learner(config, obs_size)
    return learner_flags(name, config.algos.get(name) if name else None)


def batch_state_bytes(config: StudyConfig, learner: str | None, obs_size: int, maps: int) -> int:
    """Rough bytes of one learner's training state on ``maps`` maps trained as one batch (a
    suite's unit of work): see :func:`estimate_state_bytes`."""
    n, m = config.protocol.experiments, config.protocol.episodes
    algo = None if learner is None else config.algos[learner]
    per = 0 if algo is None else _learner_state_bytes(algo, obs_size, config.connectivity)
    return maps * n * (13 * m + per)


def estimate_state_bytes(config: StudyConfig, obs_size: int) -> int:
    """Rough bytes of the batched training state of the largest learner (the masked variants
    included: their replay buffer or rollout also keeps a mask of allowed moves), with the
    networks, their optimiser moments and gradients, and PPO's minibatch activations
    (``benchmarks/memory.py`` checks it against the measured peak)."""
    name, _ = _largest_learner(config, obs_size)
    return batch_state_bytes(config, name, obs_size, 1)


def check_before_training(config: StudyConfig, grid_map, env, log, batch: int = 1) -> None:
    """Refuse a study that cannot fit in memory or whose world rewards a collision or a detour
    (the exact check of gridnav.world.exact), and say when the learners get an oracle.
    ``batch`` maps train together, multiplying the training state."""
    from gridnav.world.exact import require_safe_world

    need = batch * estimate_state_bytes(config, env.observation_size)
    limit, limit_words = memory_limit()
    if need > limit:
        maps = f" x {batch} maps" if batch > 1 else ""
        raise ValueError(
            f"experiments: {config.protocol.experiments} experiments x "
            f"{config.protocol.episodes} episodes{maps} need about {need / 1024**3:.1f} GiB of "
            f"training state; allowed at most {limit_words}; lower it with "
            f"{lowering_flags(config, env.observation_size)}"
        )
    require_safe_world(grid_map, config.world, learner_discounts(config))
    for oracle in config.oracles:
        log(f"note: ORACLE information for the learners: {oracle}")
