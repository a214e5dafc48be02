"""Where the time of one DQN iteration goes: its parts timed apart, N experiments, paper map.

    python benchmarks/dqn_breakdown.py [--experiments 100] [--trips 200] [--repeats 5]
                                       [--parts all] [--write]

One ``DQN.iterate`` (gridnav/agents/dqn.py) is ``train_freq`` env steps (``_env_step``: an
epsilon-greedy forward pass, ``env.step`` with ``auto_reset``, the episode log, a replay write)
and one ``_update`` (a uniform minibatch gathered from the replay buffer, the TD loss and its
gradient, one optax step). Each part here is built from the learner's own methods and
attributes (``q_values``, ``epsilon``, ``_loss_and_max_q``, ``optimizer``, ``env``) or, where
dqn.py does the work inline, from the same lines; it runs vmapped over the N experiments, as
the runner does, ``--trips`` times inside one jitted ``lax.fori_loop``, so dispatch costs
nothing. Every trip reads fresh inputs (a bank row picked by the trip counter, or the state the
previous trip left: env state, buffer, parameters, optimiser state, PRNG key) and writes its
outputs into the loop carry, so XLA can neither hoist the work out of the loop nor drop it.
The whole iteration is ``runner.make_chunk`` itself; the two groups are the learner's own
``_env_step`` (scanned ``train_freq`` times, as ``iterate`` does) and ``_update``.

The state is the runner's (``runner.init_states(learner, params, N, 100_000, seed)``, diagnostics
on) with the replay buffer full of random transitions and the step count past the epsilon decay,
so the minibatch gathers hit the whole buffer as in most of a real run. Each program is compiled
first (a warm-up call follows), then timed ``--repeats`` times; the table gives the medians in
microseconds per experiment and call, per experiment-iteration (times the calls per iteration)
and as a share of the whole iteration. The parts' sum need not equal the whole: inside
``iterate`` XLA fuses across parts, and the whole has bookkeeping (freezing, the target copy,
diagnostics) no part has. ``--parts`` times only the named ones (``PART_KEYS``; shares need
``whole``). ``--write`` puts the table into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import (  # noqa: E402  (the benchmarks' shared module)
    jax_batched_matmul_gflops,
    load_average,
    machine_line,
    matmul_gflops,
    md_table,
    median_seconds,
    require_positive,
    update_section,
    versions_line,
)

BANK = 16
"""Distinct input rows a part cycles through (trip i reads row i % BANK); the minibatch indices
have one row per trip instead, so every trip gathers rows the trips before it did not touch."""

EPISODES = 100_000
"""Episodes per experiment of the state: enough that no experiment finishes while timed."""


PART_KEYS = (
    "draws", "act", "env", "log", "write", "sample", "grad", "opt", "collect", "update", "whole",
)  # fmt: skip
"""The ``--parts`` names, in the table's order (the last three: the two groups and the whole)."""


@dataclass
class Part:
    """One timed program: ``program(carry, *consts)`` runs ``trips`` trips of the part."""

    key: str  # its --parts name
    name: str
    calls: int  # calls per DQN iteration
    program: Any  # jitted, the carry donated
    setup: Any  # () -> (carry, consts), built when timed, so only one carry lives at a time
    kind: str = "part"  # "part", "group" or "whole"
    unwrap: Any = None  # output -> next carry (None: the output is the carry)


def build(experiments: int, seed: int = 0):
    """``(learner, env params, batched state)``: default DQN on the paper map without the bump
    escape (the parts below are the plain epsilon-greedy lines; the escape adds a mask), the
    state in the steady state of a run (replay buffer full of random transitions, epsilon
    decayed)."""
    import jax.numpy as jnp
    import numpy as np

    from gridnav.agents.registry import learner_classes
    from gridnav.experiments import runner
    from gridnav.world.env import GridNavEnv, WorldConfig
    from gridnav.world.mapfiles import load_map

    grid_map = load_map("paper")
    env = GridNavEnv.for_map(grid_map)
    cls, cfg = learner_classes("dqn")
    config = cfg(bump_escape=False)
    learner = cls(env, config)
    params = env.make_params(grid_map, WorldConfig(), discount=config.gamma)
    state = runner.init_states(learner, params, experiments, EPISODES, seed)

    rng = np.random.default_rng(seed)
    n, cap, d = experiments, config.buffer_size, env.observation_size
    buffer = state.buffer._replace(
        obs=jnp.asarray(rng.random((n, cap, d), np.float32)),
        action=jnp.asarray(rng.integers(0, env.num_actions, (n, cap), np.int32)),
        reward=jnp.asarray(rng.standard_normal((n, cap), np.float32)),
        next_obs=jnp.asarray(rng.random((n, cap, d), np.float32)),
        terminated=jnp.asarray(rng.random((n, cap)) < 0.01),
        ptr=jnp.asarray(rng.integers(0, cap, n, np.int32)),
        size=jnp.full(n, cap, jnp.int32),
    )
    step = max(config.eps_decay_steps, config.learning_starts)
    state = state._replace(buffer=buffer, step=jnp.full(n, step, jnp.int32))
    return learner, params, state


class _Kit:
    """What the part builders share: the timed loop, bank rows, copies and random banks."""

    def __init__(self, experiments: int, trips: int, seed: int):
        import numpy as np

        self.n, self.trips = experiments, trips
        self.rng = np.random.default_rng(seed + 1)

    def looped(self, body):
        """``body(i, carry, *consts) -> carry`` run ``trips`` times in one jitted fori_loop."""
        import jax

        def run(carry, *consts):
            return jax.lax.fori_loop(0, self.trips, lambda i, s: body(i, s, *consts), carry)

        return jax.jit(run, donate_argnums=0)

    @staticmethod
    def row(bank, i):
        """Row ``i % depth`` of every leaf of a bank (leading axis: the bank's depth)."""
        import jax

        return jax.tree.map(
            lambda x: jax.lax.dynamic_index_in_dim(x, i % x.shape[0], keepdims=False), bank
        )

    @staticmethod
    def copy(tree):
        """Fresh arrays (a donated carry must not share buffers with the base state)."""
        import jax
        import jax.numpy as jnp

        return jax.tree.map(jnp.copy, tree)

    @staticmethod
    def zeros_of(fn, *args):
        """Zeros shaped like ``fn(*args)``: a carry's first value."""
        import jax
        import jax.numpy as jnp

        return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(fn, *args))

    def floats(self, *shape):
        import jax.numpy as jnp
        import numpy as np

        return jnp.asarray(self.rng.random(shape, np.float32))

    def ints(self, high: int, *shape):
        import jax.numpy as jnp
        import numpy as np

        return jnp.asarray(self.rng.integers(0, high, shape, np.int32))

    def words(self, *shape):
        import jax.numpy as jnp
        import numpy as np

        return jnp.asarray(self.rng.integers(0, 2**32, shape, np.uint32))

    def flags(self, p: float, *shape):
        import jax.numpy as jnp

        return jnp.asarray(self.rng.random(shape) < p)


def _acting_parts(learner, env_params, state, kit: _Kit) -> list[Part]:
    """The PRNG draws of ``iterate`` and the pieces of ``_env_step`` (no mask: not safe)."""
    import jax
    import jax.numpy as jnp

    from gridnav.agents.dqn import Buffer
    from gridnav.agents.episodes import record_step
    from gridnav.world.env import auto_reset

    c, env, n, vmap = learner.config, learner.env, kit.n, jax.vmap
    tf, a, d = c.train_freq, env.num_actions, env.observation_size

    def draws(key):  # the first lines of DQN.iterate: one split and one bits call
        keys = jax.random.split(key, 2 + tf)
        key, k_bits = keys[0], keys[1]  # keys[2:] go to env.step and auto_reset, which drop them
        bits = jax.random.bits(k_bits, (tf * 2 + c.batch_size,), jnp.uint32)
        uniforms = (bits[:tf] >> 8).astype(jnp.float32) * (2.0**-24)
        randoms = (bits[tf : 2 * tf] % a).astype(jnp.int32)
        return key, (uniforms, randoms, bits[2 * tf :])

    def act(params, step, obs, u, rand):  # the epsilon-greedy lines of DQN._env_step
        q = learner.q_values(params, obs)
        return jnp.where(u < learner.epsilon(step), rand, jnp.argmax(q))

    def act_trip(i, s, params, bank):
        step, _ = s
        return step + 1, vmap(act)(params, step, *kit.row(bank, i))

    # as DQN._env_step calls them (its for_episode is the identity without a turn warm-up)
    def env_step(env_state, action, key, env_params):
        next_obs, env_state, reward, term, trunc, info = env.step(
            key, env_state, action, env_params
        )
        next_obs = next_obs.reshape(-1)
        done = term | trunc
        obs, env_state = auto_reset(env, key, env_params, next_obs, env_state, done)
        out = (next_obs, reward, term, done, info["collided"], info["reached_goal"])
        return env_state, obs.reshape(-1), out

    env_all = vmap(env_step, in_axes=(0, 0, 0, None))

    def env_setup():
        args = (state.env_state, jnp.zeros(n, jnp.int32), state.key, env_params)
        carry = (kit.copy(state.env_state), *kit.zeros_of(env_all, *args)[1:])
        return carry, (env_params, state.key, kit.ints(a, BANK, n))

    write = Buffer.push  # DQN._env_step's replay write

    def write_bank():
        return (
            kit.floats(BANK, n, d),
            kit.ints(a, BANK, n),
            kit.floats(BANK, n),
            kit.floats(BANK, n, d),
            kit.flags(0.01, BANK, n),
        )

    def log_bank():  # reward, collided, reached, done
        return (kit.floats(BANK, n), kit.flags(0.1, BANK, n), *(kit.flags(0.01, BANK, n),) * 2)

    return [
        Part(
            "draws",
            "random draws (split + bits)",
            1,
            kit.looped(lambda i, s: vmap(draws)(s[0])),
            lambda: (
                (kit.copy(state.key), kit.zeros_of(lambda k: vmap(draws)(k)[1], state.key)),
                (),
            ),
        ),
        Part(
            "act",
            "action selection (Q forward, epsilon-greedy)",
            tf,
            kit.looped(act_trip),
            lambda: (
                (kit.copy(state.step), jnp.zeros(n, jnp.int32)),
                (state.params, (kit.floats(BANK, n, d), kit.floats(BANK, n), kit.ints(a, BANK, n))),
            ),
        ),
        Part(
            "env",
            "env step (env.step + auto_reset)",
            tf,
            kit.looped(lambda i, s, p, keys, actions: env_all(s[0], kit.row(actions, i), keys, p)),
            env_setup,
        ),
        Part(
            "log",
            "episode log (record_step)",
            tf,
            kit.looped(lambda i, log, bank: vmap(record_step)(log, *kit.row(bank, i))),
            lambda: (kit.copy(state.log), (log_bank(),)),
        ),
        Part(
            "write",
            "replay write",
            tf,
            kit.looped(lambda i, b, bank: vmap(write)(b, *kit.row(bank, i))),
            lambda: (kit.copy(state.buffer), (write_bank(),)),
        ),
    ]


def _update_parts(learner, state, kit: _Kit) -> list[Part]:
    """The pieces of ``_update``: the gathers, the loss and its gradient, the optax step."""
    import jax
    import optax

    from gridnav.agents.dqn import Buffer

    c, n, vmap = learner.config, kit.n, jax.vmap
    grad = vmap(jax.value_and_grad(learner._loss_and_max_q, has_aux=True))

    def batches():  # BANK minibatches per experiment, gathered as _update gathers them
        bits = kit.words(BANK, n, c.batch_size)
        return jax.jit(vmap(vmap(Buffer.sample), in_axes=(None, 0)))(state.buffer, bits)

    def sample_setup():
        bits = kit.words(kit.trips, n, c.batch_size)  # fresh rows every trip
        return kit.zeros_of(vmap(Buffer.sample), state.buffer, bits[0]), (state.buffer, bits)

    def grad_setup():
        bank = batches()
        carry = kit.zeros_of(grad, state.params, state.target, kit.row(bank, 0))
        return carry, (state.params, state.target, bank)

    def opt(params, opt_state, grads):  # the learner's optax chain: clip, Adam, its schedule
        updates, opt_state = learner.optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state

    def opt_setup():  # real gradients, one per bank row
        bank = jax.jit(vmap(grad, in_axes=(None, None, 0)))(state.params, state.target, batches())
        return (kit.copy(state.params), kit.copy(state.opt_state)), (bank[1],)

    return [
        Part(
            "sample",
            f"replay sample ({c.batch_size} rows)",
            1,
            kit.looped(lambda i, s, buffer, bits: vmap(Buffer.sample)(buffer, kit.row(bits, i))),
            sample_setup,
        ),
        Part(
            "grad",
            "forward/backward (TD loss + grad)",
            1,
            kit.looped(lambda i, s, params, target, bank: grad(params, target, kit.row(bank, i))),
            grad_setup,
        ),
        Part(
            "opt",
            "optimizer update (optax update + apply)",
            1,
            kit.looped(lambda i, s, bank: vmap(opt)(*s, kit.row(bank, i))),
            opt_setup,
        ),
    ]


def _whole_parts(learner, env_params, state, kit: _Kit) -> list[Part]:
    """The learner's own ``_env_step`` (scanned as ``iterate`` scans it) and ``_update``, and
    the runner's chunk of whole iterations."""
    import jax

    from gridnav.experiments import runner

    c, n, vmap = learner.config, kit.n, jax.vmap
    tf = c.train_freq

    def collect(s, env_params, u, rand, keys):
        def one(s, xs):
            return learner._env_step(s, env_params, *xs), None

        return jax.lax.scan(one, s, (u, rand, keys))[0]

    def collect_trip(i, s, env_params, keys, bank):
        return vmap(collect, in_axes=(0, None, 0, 0, 0))(s, env_params, *kit.row(bank, i), keys)

    def collect_setup():
        keys = vmap(lambda k: jax.random.split(k, tf))(state.key)
        bank = (kit.floats(BANK, n, tf), kit.ints(learner.env.num_actions, BANK, n, tf))
        return kit.copy(state), (env_params, keys, bank)

    def update(s, bits):
        return learner._update(s, s._replace(step=s.step + tf), bits, env_params)

    return [
        Part(
            "collect",
            f"collect: {tf} x DQN._env_step",
            1,
            kit.looped(collect_trip),
            collect_setup,
            kind="group",
        ),
        Part(
            "update",
            "update: DQN._update",
            1,
            kit.looped(lambda i, s, bits: vmap(update)(s, kit.row(bits, i))),
            lambda: (kit.copy(state), (kit.words(kit.trips, n, c.batch_size),)),
            kind="group",
        ),
        Part(
            "whole",
            "whole iterate (runner.make_chunk)",
            1,
            runner.make_chunk(learner, kit.trips),
            lambda: (kit.copy(state), (env_params,)),
            kind="whole",
            unwrap=lambda out: out[1],
        ),
    ]


def make_parts(learner, env_params, state, trips: int, seed: int = 0) -> list[Part]:
    """The parts of one iteration, the two groups and the whole, each ready to time."""
    kit = _Kit(int(state.step.shape[0]), trips, seed)
    return [
        *_acting_parts(learner, env_params, state, kit),
        *_update_parts(learner, state, kit),
        *_whole_parts(learner, env_params, state, kit),
    ]


def time_part(part: Part, repeats: int) -> tuple[float, float]:
    """(compile seconds, median seconds of one program call of ``trips`` trips)."""
    import jax

    unwrap = part.unwrap or (lambda out: out)
    carry, consts = part.setup()
    t0 = time.perf_counter()
    compiled = part.program.lower(carry, *consts).compile()
    compile_s = time.perf_counter() - t0
    holder = [jax.block_until_ready(unwrap(compiled(carry, *consts)))]  # warm-up
    del carry

    def call():
        holder[0] = unwrap(compiled(holder[0], *consts))
        return holder[0]

    seconds = median_seconds(call, repeats, finish=jax.block_until_ready)
    holder.clear()
    return compile_s, seconds


def flop_counts(learner) -> tuple[int, int]:
    """(FLOPs of one iteration per experiment, ``learner.flops_per_iteration()``; those of its
    update alone: the count less the ``train_freq`` acting forwards)."""
    from gridnav.agents.networks import count_macs

    c, env = learner.config, learner.env
    total = int(learner.flops_per_iteration())
    acting = 2 * count_macs((env.observation_size, *c.hidden, env.num_actions)) * c.train_freq
    return total, total - acting


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", type=int, default=100)
    parser.add_argument(
        "--trips", type=int, default=200, help="calls of each part inside one compiled loop"
    )
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--parts", default="all", help="comma-separated, of: all," + ",".join(PART_KEYS)
    )
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    args = parser.parse_args(argv)
    require_positive(parser, args, ("experiments", "trips", "repeats"))
    keys = [k.strip() for k in args.parts.split(",") if k.strip()]
    unknown = sorted(set(keys) - {"all", *PART_KEYS})
    if unknown or not keys:
        parser.error(f"--parts: got {args.parts!r}, allowed all or " + ",".join(PART_KEYS))
    args.parts = list(PART_KEYS) if "all" in keys else [k for k in PART_KEYS if k in keys]
    return args


def report(learner, results: dict, n: int) -> tuple[list, str, list[str]]:
    """(table rows, the Markdown table, the notes under it) from ``{key: (Part, us per call
    and experiment)}``; shares need the whole, the FLOP rates the parts they are of."""
    whole = results["whole"][1] if "whole" in results else None
    own = [(p, us) for p, us in results.values() if p.kind == "part"]
    total = sum(us * p.calls for p, us in own)
    every = all(key in results for key in PART_KEYS[:8])  # every part ran

    def line(name, calls, per_call, per_iter):
        share = f"{100 * per_iter / whole:.1f}%" if whole else "-"
        return [name, calls, per_call, f"{per_iter:.2f}", share]

    rows = [line(p.name, str(p.calls), f"{us:.3f}", us * p.calls) for p, us in own]
    if own:
        rows.append(
            line("**sum of the parts**" if every else "sum of the parts timed", "", "", total)
        )
    rows += [
        line(p.name, str(p.calls), f"{us:.3f}", us * p.calls)
        for p, us in results.values()
        if p.kind != "part"
    ]
    if whole and every:
        rows.append(line("whole minus the sum of the parts", "", "", whole - total))
    headers = ["part", "calls / iteration", "us / call / exp", "us / exp-iteration", "of whole"]
    notes = []
    if own:
        big, us = max(own, key=lambda v: v[1] * v[0].calls)
        share = f", {100 * us * big.calls / whole:.0f}% of the whole" if whole else ""
        which = "part" if every else "of the parts timed"
        notes.append(
            f"Largest {which}: {big.name}, {us * big.calls:.2f} us per experiment-iteration{share}."
        )
    if whole and every:
        notes.append(
            f"The parts sum to {total:.2f} us per experiment-iteration against {whole:.2f} us "
            "for the whole iterate: the sum need not equal the whole (XLA fuses across the "
            "parts inside iterate, and the whole also freezes parameters, copies the target "
            "and adds diagnostics; each part alone pays its own loop and memory passes)."
        )
    notes.append(flops_note(learner, results, n))
    return rows, md_table(headers, rows), notes


def flops_note(learner, results: dict, n: int) -> str:
    """The FLOP counts, the rates achieved by the parts that ran, the machine's matmul rates."""
    c = learner.config
    flops, update_flops = flop_counts(learner)
    rates = []
    for key, flop, what in (
        ("grad", update_flops, "forward/backward"),
        ("update", update_flops, "the whole update (`_update`)"),
        ("whole", flops, "the whole iterate"),
    ):
        if key in results:
            rates.append(f"{what} {flop / (results[key][1] * 1e-6) / 1e9:.2f} GFLOP/s")
    hidden = c.hidden[0]
    numpy_rate = matmul_gflops(1024)
    jax_rate = jax_batched_matmul_gflops(n, c.batch_size, hidden, hidden)
    achieved = f" Achieved: {', '.join(rates)}." if rates else ""
    return (
        f"FLOPs per experiment-iteration (`learner.flops_per_iteration()`): {flops:,}, of "
        f"which the update (target forward, online forward and backward on {c.batch_size} "
        f"rows) {update_flops:,}.{achieved} The machine: float32 matmul {numpy_rate:.1f} "
        f"GFLOP/s (NumPy 1024x1024), {jax_rate:.1f} GFLOP/s for {n} batched "
        f"({c.batch_size}x{hidden})@({hidden}x{hidden}) through jax.jit."
    )


def main(argv=None):
    args = parse_args(argv)
    n, load_start = args.experiments, load_average()
    learner, env_params, state = build(n, args.seed)
    c = learner.config
    parts = make_parts(learner, env_params, state, args.trips, args.seed)
    parts = [p for p in parts if p.key in args.parts]
    print(
        f"DQN defaults (hidden {c.hidden}, batch {c.batch_size}, train_freq {c.train_freq}, "
        f"buffer {c.buffer_size:,}), paper map, {n} experiments, {args.trips} trips per call, "
        f"median of {args.repeats}; load average at the start: {load_start}\n",
        flush=True,
    )
    results = {}
    for part in parts:
        compile_s, seconds = time_part(part, args.repeats)
        results[part.key] = (part, seconds / args.trips / n * 1e6)  # us per call and experiment
        print(
            f"  {part.name:<46} compile {compile_s:5.1f} s, {results[part.key][1]:8.3f} us "
            "per call and experiment",
            flush=True,
        )
    del parts, state
    rows, table, notes = report(learner, results, n)
    print()
    print(table)
    print()
    print("\n\n".join(notes))
    print(f"\nload average at the start: {load_start}; at the end: {load_average()}")
    if args.write:
        body = "\n".join(
            [
                "## DQN: where one iteration's time goes",
                "",
                f"`python benchmarks/dqn_breakdown.py --experiments {n} --trips {args.trips} "
                f"--repeats {args.repeats} --parts {','.join(args.parts)} --write`: each part "
                "of `DQN.iterate` (default config without the bump escape, paper map) "
                "vmapped over the experiments and "
                f"run {args.trips} times inside one jitted loop, from a state with a full "
                f"replay buffer; median of {args.repeats} calls after a warm-up, in "
                "microseconds per experiment (per call, and per iteration: times the calls "
                "per iteration).",
                "",
                table,
                "",
                *[f"{note}\n" for note in notes],
                f"{machine_line()} ({load_start} at the start). {versions_line()}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "dqn-breakdown", body)
    return rows


if __name__ == "__main__":
    main()
