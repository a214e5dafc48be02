"""Where a navigator training update spends its time, and the bound its FLOPs set.

    python benchmarks/navigator_speed.py [--envs 128] [--n-steps 64] [--repeats 5] [--write]

Times, each the median of ``--repeats`` calls of a compiled program (compile excluded): drawing
the update's fresh maps (every family, both placements), one env step of every world with its
auto-reset, one policy forward pass over the rollout's observations, one minibatch's gradient
and Adam step, and the whole update. The FLOP bound is the update's network multiply-adds
(two forward passes per rollout step: the action and the value of the true next observation;
a forward and a backward, counted as three forwards, per minibatch sample and epoch) at this
machine's float32 matmul rate; ``--write`` puts the table into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common import machine_line, matmul_gflops, md_table, median_seconds, update_section


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=None)
    parser.add_argument("--n-steps", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats: allowed an integer >= 1")

    import jax
    import jax.numpy as jnp
    import optax

    from gridnav.agents import navigator_net as net
    from gridnav.agents.navigator import NavigatorConfig, draw_stream, make_trainer, time_limit

    given = {k: v for k, v in (("envs", args.envs), ("n_steps", args.n_steps)) if v}
    config = NavigatorConfig(**given)
    world, E, T = config.world, config.envs, config.n_steps
    init, update = make_trainer(config)
    state = jax.jit(init)(jax.random.key(0))
    step_update = jax.jit(update)
    jax.block_until_ready(step_update(state))
    finish = jax.block_until_ready

    draw = jax.jit(lambda k: draw_stream(k, config, E * config.queue))
    finish(draw(jax.random.key(1)))
    maps = draw_stream(jax.random.key(2), config, E)
    limit = time_limit(maps.size, config.steps_per_cell)
    obs, env = jax.vmap(world.reset)(
        maps.obstacles, maps.size, maps.start, maps.goal, maps.optimal, limit
    )
    actions = jnp.zeros(E, jnp.int32)

    @jax.jit
    def env_step(env):
        o, s, r, term, trunc, _ = jax.vmap(world.step, (0, 0, None))(env, actions, config.params)
        reset = jax.vmap(world.reset)(
            maps.obstacles, maps.size, maps.start, maps.goal, maps.optimal, limit
        )
        return jax.tree.map(
            lambda a, b: jnp.where((term | trunc).reshape(-1, *[1] * (a.ndim - 1)), a, b),
            reset[1],
            s,
        )

    finish(env_step(env))
    expert = jax.jit(jax.vmap(world.planner_moves))  # the planner's moves, for imitation
    finish(expert(env))
    params = state.params
    rollout_obs = jnp.zeros((E * T, world.observation_size))
    forward = jax.jit(lambda p, o: net.apply(p, o, world.window))
    finish(forward(params, rollout_obs))
    size = E * T // config.minibatches
    batch = rollout_obs[:size]
    opt = optax.adam(1e-3)
    opt_state = opt.init(params)

    @jax.jit
    def sgd(params, opt_state):
        def loss(p):
            logits, value = net.apply(p, batch, world.window)
            return (jax.nn.log_softmax(logits)[:, 0]).mean() + (value**2).mean()

        g = jax.grad(loss)(params)
        u, opt_state = opt.update(g, opt_state, params)
        return optax.apply_updates(params, u), opt_state

    finish(sgd(params, opt_state))
    r = args.repeats
    t_maps = median_seconds(lambda: draw(jax.random.key(1)), r, finish=finish)
    t_env = median_seconds(lambda: env_step(env), r, finish=finish)
    t_expert = median_seconds(lambda: expert(env), r, finish=finish)
    t_fwd = median_seconds(lambda: forward(params, rollout_obs), r, finish=finish)
    t_sgd = median_seconds(lambda: sgd(params, opt_state), r, finish=finish)
    t_update = median_seconds(lambda: step_update(state), r, finish=finish)

    macs = net.count_macs(world.window, world.extras, config.conv, config.hidden)
    samples = E * T
    flops = 2 * macs * (2 * samples + 3 * samples * config.epochs)
    rate = matmul_gflops(1024) * 1e9
    n_sgd = config.epochs * config.minibatches
    rows = [
        ["fresh maps for one update", f"{E * config.queue}", f"{t_maps:.3f}", f"{t_maps:.3f}"],
        [
            "env step + auto-reset, every world",
            f"{E} x {T}",
            f"{t_env * 1000:.2f} ms",
            f"{t_env * T:.3f}",
        ],
        [
            "planner's move (imitation), every world",
            f"{E} x {T}",
            f"{t_expert * 1000:.2f} ms",
            f"{t_expert * T:.3f}",
        ],
        ["policy forward over the rollout", f"{samples} x 2", f"{t_fwd:.3f}", f"{2 * t_fwd:.3f}"],
        ["minibatch gradient + Adam", f"{size} x {n_sgd}", f"{t_sgd:.3f}", f"{t_sgd * n_sgd:.3f}"],
        ["whole update (measured)", "1", f"{t_update:.3f}", f"{t_update:.3f}"],
        [
            "FLOP bound of the network's work",
            f"{flops / 1e9:.1f} GFLOP",
            f"{rate / 1e9:.0f} GFLOP/s",
            f"{flops / rate:.3f}",
        ],
    ]
    headers = ["part", "count", "one call (s)", "per update (s)"]
    body = "\n\n".join(
        [
            "## Navigator training: where an update's time goes",
            "`python benchmarks/navigator_speed.py"
            + "".join(f" --{k.replace('_', '-')} {v}" for k, v in given.items())
            + f" --repeats {r}{' --write' if args.write else ''}`",
            machine_line(),
            f"{E} worlds x {T} steps per update, {config.epochs} epochs x {config.minibatches} "
            f"minibatches, {macs:,} multiply-adds per forward pass; {config.updates} updates in "
            f"the default run: {config.updates * t_update / 60:.1f} min at the measured update, "
            f"{config.updates * flops / rate / 60:.1f} min at the FLOP bound.",
            md_table(headers, rows),
            "The world's part of an update (its maps, env steps and the planner's moves): "
            f"{(t_maps + T * (t_env + t_expert)) / t_update:.0%} of the measured update. The "
            "second forward pass (the value of the true next observation) runs only in rollout "
            "steps where some world timed out, so the update does less than the table's "
            "two forwards per step.",
        ]
    )
    print(body)
    if args.write:
        update_section(
            Path(__file__).resolve().parent.parent / "BENCHMARKS.md", "navigator-speed", body
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
