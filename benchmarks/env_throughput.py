"""Env steps per second of the pure JAX world, batched.

Random actions are drawn inside the compiled loop (``jax.random`` inside ``lax.scan``, once per
step: see ``make_rollout``), the envs are ``vmap``-ed and restarted with
``gridnav.world.env.auto_reset``; compile time is measured apart and the table gives the median
of a few timed repeats. Defaults: the paper map and every
``WorldConfig``/``GridNavEnv`` default.

    .venv/bin/python benchmarks/env_throughput.py
    .venv/bin/python benchmarks/env_throughput.py --envs 1 100 10000 --steps 1000 --repeats 5
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp

from gridnav.world.env import OBSERVATION_MODES, GridNavEnv, WorldConfig, auto_reset
from gridnav.world.maps import paper_map

SAMPLERS = ("bits", "randint")


def action_sampler(num_envs: int, num_actions: int, sampler: str = "bits"):
    """``(draw, cut)``: ``cut(draw(key))`` is i32[num_envs] uniform random actions.

    ``bits``: ``draw`` gives one 32-bit random word per ``32 / log2(num_actions)`` envs and
    ``cut`` cuts the words into fields (exact for the 4 or 8 actions, which are powers of two);
    ``randint``: ``draw`` is ``jax.random.randint``, which draws 32-bit words per env twice and
    costs more than the 4-connected env step itself, and ``cut`` keeps it.
    """
    if sampler == "randint" or num_actions & (num_actions - 1):
        return (lambda key: jax.random.randint(key, (num_envs,), 0, num_actions)), (lambda a: a)
    bits = num_actions.bit_length() - 1
    per_word = 32 // bits

    def draw(key):
        return jax.random.bits(key, (-(-num_envs // per_word),), jnp.uint32)

    def cut(words):
        shifts = jnp.arange(per_word, dtype=jnp.uint32) * bits
        fields = (words[:, None] >> shifts) & (num_actions - 1)
        return fields.reshape(-1)[:num_envs].astype(jnp.int32)

    return draw, cut


def make_rollout(env: GridNavEnv, params, num_envs: int, num_steps: int, sampler: str = "bits"):
    """``rollout(key, obs, state) -> (obs, state, reward_sum, episodes)``: ``num_steps`` steps of
    ``num_envs`` envs with uniformly random actions, auto-reset on termination or truncation."""
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    reset = jax.vmap(auto_reset, in_axes=(None, 0, None, 0, 0, 0))

    draw, cut = action_sampler(num_envs, env.num_actions, sampler)

    def rollout(key, obs, state):
        def body(carry, key):
            obs, state, reward_sum, episodes, drawn = carry
            k_act, k_step, k_reset = jax.random.split(key, 3)
            step_keys = jax.random.split(k_step, num_envs)
            actions = cut(drawn)
            obs, state, reward, terminated, truncated, _ = step(step_keys, state, actions, params)
            done = terminated | truncated
            obs, state = reset(env, jax.random.split(k_reset, num_envs), params, obs, state, done)
            return (obs, state, reward_sum + reward, episodes + done, draw(k_act)), None

        # The next step's random words travel in the loop's carry, so each is drawn once per
        # step: drawn where they were used, XLA fused the sampler's threefry into each of the
        # step's loops that reads an action and recomputed it for every env there, which cost
        # more than the step. The totals are kept per env and reduced once at the end: a
        # reduction over the envs at every step cost more than some parts of the step (navix's
        # state keeps its reward per env too).
        first, key = jax.random.split(key)
        zeros = jnp.zeros(num_envs, jnp.float32), jnp.zeros(num_envs, jnp.int32)
        (obs, state, reward_sum, episodes, _), _ = jax.lax.scan(
            body, (obs, state, *zeros, draw(first)), jax.random.split(key, num_steps)
        )
        return obs, state, reward_sum.sum(), episodes.sum()

    return jax.jit(rollout)


def measure(
    env: GridNavEnv, params, num_envs: int, num_steps: int, repeats: int, sampler: str = "bits"
) -> dict:
    """Compile seconds, median seconds per rollout and steps per second for one batch size."""
    keys = jax.random.split(jax.random.key(0), num_envs)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    rollout = make_rollout(env, params, num_envs, num_steps, sampler)
    start = time.perf_counter()
    compiled = rollout.lower(jax.random.key(1), obs, state).compile()
    compile_s = time.perf_counter() - start
    out = jax.block_until_ready(compiled(jax.random.key(2), obs, state))  # warm-up
    times = []
    for i in range(repeats):
        start = time.perf_counter()
        out = jax.block_until_ready(compiled(jax.random.key(3 + i), out[0], out[1]))
        times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return {
        "envs": num_envs,
        "steps": num_steps,
        "compile_s": compile_s,
        "run_s": median,
        "steps_per_s": num_envs * num_steps / median,
        "best_steps_per_s": num_envs * num_steps / min(times),
        "episodes": int(out[3]),
    }


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--envs",
        type=int,
        nargs="+",
        default=[1, 100, 10_000],
        help="vmapped env counts to time (default: 1 100 10000)",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="steps per timed rollout (default: about 2M env steps, 100..10000)",
    )
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (median reported)")
    parser.add_argument("--observation", choices=OBSERVATION_MODES, default="local")
    parser.add_argument("--connectivity", type=int, choices=(4, 8), default=4)
    parser.add_argument("--shaping", type=float, default=WorldConfig.shaping)
    parser.add_argument(
        "--sampler",
        choices=SAMPLERS,
        default="bits",
        help="how random actions are drawn (see action_sampler)",
    )
    args = parser.parse_args(argv)
    if any(n < 1 for n in args.envs) or (args.steps is not None and args.steps < 1):
        parser.error("--envs and --steps: allowed integers >= 1")
    if args.repeats < 1:
        parser.error(f"--repeats: got {args.repeats}, allowed an integer >= 1")
    return args


def main(argv=None) -> list[dict]:
    """Time every ``--envs`` batch size, print a table and return its rows."""
    args = parse_args(argv)
    grid_map = paper_map(args.connectivity)
    env = GridNavEnv.for_map(grid_map, args.observation)
    params = env.make_params(grid_map, WorldConfig(shaping=args.shaping))
    print(
        f"paper map {grid_map.width}x{grid_map.height}, {args.connectivity}-connected, "
        f"observation={args.observation}, shaping={args.shaping}, sampler={args.sampler}, "
        f"backend={jax.default_backend()} ({jax.device_count()} device)"
    )
    header = (
        f"{'envs':>7} {'steps':>6} {'compile s':>10} {'median s':>9} {'steps/s (median)':>17} "
        f"{'steps/s (best)':>15} {'episodes':>9}"
    )
    print(header)
    print("-" * len(header))
    rows = []
    for num_envs in args.envs:
        steps = args.steps or min(10_000, max(100, 2_000_000 // num_envs))
        row = measure(env, params, num_envs, steps, args.repeats, args.sampler)
        rows.append(row)
        print(
            f"{row['envs']:>7} {row['steps']:>6} {row['compile_s']:>10.2f} {row['run_s']:>9.4f} "
            f"{row['steps_per_s']:>17,.0f} {row['best_steps_per_s']:>15,.0f} {row['episodes']:>9}"
        )
    return rows


if __name__ == "__main__":
    main()
