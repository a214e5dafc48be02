"""Why PPO collides more while it trains when it sees its heading (issue 17's open question).

Three PPO runs on the paper map with the same experiment keys and no turn cost:

- ``plain``: the default observation (12 inputs);
- ``heading``: the heading in the state and one-hot in the observation (16 inputs);
- ``zeroed``: the heading world with the four heading inputs always zero, so the network has
  the second run's size but not its information.

For each it prints the training collisions per experiment (mean, 95 % bootstrap interval),
the collisions per episode in bins of episodes, and, for the final policies acting
stochastically as in training (1,200 steps per experiment), the collisions per 1,000 steps
and how many of them were moves straight on (repeating the robot's last move).

    python examples/ppo_heading_collisions.py [--experiments 100] [--episodes 500] [--seed 0]
"""

from __future__ import annotations

import argparse

BINS = (0, 50, 100, 200, 300, 400, 500)
STEPS = 1200
"""Steps per experiment of the final policies (about 60 episodes of a trained policy)."""


def _env(kind: str):
    from gridnav.world.env import GridNavEnv, WorldConfig
    from gridnav.world.maps import paper_map

    class ZeroedHeading(GridNavEnv):
        """The heading world with its heading inputs blanked (same network size)."""

        # The step observes through _observe_cell (it has the new cell's index already), and
        # observe through it too, so blanking there reaches every observation.
        def _observe_cell(self, cell, state, params):
            return super()._observe_cell(cell, state, params).at[12:].set(0.0)

    grid, world = paper_map(), WorldConfig(heading=kind != "plain")
    cls = ZeroedHeading if kind == "zeroed" else GridNavEnv
    return grid, world, cls(grid.width, grid.height, grid.connectivity, "local", world.heading)


def final_policy_collisions(learner, env, params, policy, steps: int, seed: int):
    """(collided, straight on, the robot had a heading) bool[N, steps] of the final policies
    sampling their actions, with auto-reset."""
    import jax
    import jax.numpy as jnp

    from gridnav.world.env import auto_reset

    def rollout(p, key):
        obs, state = env.reset(key, params)

        def step(carry, k):
            obs, state = carry
            k_act, k_env = jax.random.split(k)
            action = jax.random.categorical(k_act, learner.logits(p, obs.reshape(-1)))
            nxt, new, _, term, trunc, info = env.step(k_env, state, action, params)
            nxt, new = auto_reset(env, k_env, params, nxt, new, term | trunc)
            return (nxt, new), (info["collided"], state.heading == action, state.heading >= 0)

        return jax.lax.scan(step, (obs, state), jax.random.split(key, steps))[1]

    n = jax.tree.leaves(policy)[0].shape[0]
    keys = jax.random.split(jax.random.key(seed + 7), n)
    return [jnp.asarray(x) for x in jax.jit(jax.vmap(rollout))(policy, keys)]


def main(argv=None) -> None:
    import numpy as np

    from gridnav.agents.ppo import PPO
    from gridnav.analysis.stats import describe
    from gridnav.experiments.runner import train

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--experiments", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    bins = [b for b in BINS if b < args.episodes] + [args.episodes]
    labels = [f"{a}-{b}" for a, b in zip(bins, bins[1:], strict=False)]
    print(
        "| observation | inputs | train collisions [95% CI] | per episode, episodes "
        + " / ".join(labels)
        + " | final policies: collisions per 1,000 steps | straight on: of collisions"
        " | of moves |"
    )
    print("| --- " * 7 + "|")
    for kind in ("plain", "heading", "zeroed"):
        grid, world, env = _env(kind)
        learner = PPO(env)
        params = env.make_params(grid, world, discount=learner.config.gamma)
        r = train(learner, params, args.experiments, args.episodes, seed=args.seed)
        d = describe(r.collisions.sum(axis=1), seed=args.seed)
        per_bin = [r.collisions[:, a:b].mean() for a, b in zip(bins, bins[1:], strict=False)]
        collided, straight, moved = (
            np.asarray(x)
            for x in final_policy_collisions(learner, env, params, r.policy, STEPS, args.seed)
        )
        print(
            f"| {kind} | {env.observation_size} | {d.mean:.0f} [{d.mean_lo:.0f}, {d.mean_hi:.0f}]"
            f" | {' / '.join(f'{x:.2f}' for x in per_bin)} | {1000 * collided.mean():.1f}"
            f" | {straight[collided].mean():.2f} | {straight[moved].mean():.2f} |"
        )


if __name__ == "__main__":
    main()
