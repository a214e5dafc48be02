"""gridnav beside its JAX peers, in one run: the env against navix, PPO against a PureJaxRL-style
PPO written against gymnax's API.

    python benchmarks/vs_jax_peers.py [--envs 1,100,10000] [--repeats 5] [--ppo-updates 20]
                                      [--ppo-experiments 100] [--write]

Env: env steps per second of uniformly random actions inside one jitted ``lax.scan`` (each
step's drawn in the step before and carried, on both sides: drawn where they were used, XLA
recomputed the sampler in every loop that read them), vmapped over N envs, with auto-reset,
compilation excluded, median of ``--repeats``: gridnav on an open
8x8 map (no obstacles; the core's ``local`` observation) and on the paper map, navix on
``Navix-Empty-8x8-v0`` (its default observation and auto-reset). navix needs the ``bench``
extra; without it its column says so.

PPO: seconds for ``--ppo-updates`` PPO iterations (rollout of 128 steps, 8 epochs of 2
minibatches) of ``--ppo-experiments`` independent experiments on the paper map, compile
excluded: gridnav's PPO (``runner.make_chunk``) against ``examples/gymnax_ppo.py`` (one env per
experiment, ``jax.vmap`` over experiment seeds) with the same rollout, epochs, minibatches,
learning rate, clip, entropy and value coefficients, discount, GAE lambda and 64x64 hidden
layers. What still differs is the example's own style: tanh layers (scaled-normal init with
PureJaxRL's gains) and one optimiser for one actor-critic module, value clipping, advantage
normalisation, gymnax's wrappers around the env. With ``--write`` the tables go into BENCHMARKS.md.

    python benchmarks/vs_jax_peers.py --navigator [--navigator-updates 10] [--repeats 3] [--write]

Navigator: env steps per second of training, compile excluded, ``--repeats`` rounds in which
the two sides alternate (a change of the machine's load falls on both), the ratio the median
of the rounds' ratios: gridnav's navigator trainer (``make_trainer``'s jitted update called
once per update, as ``gridnav navigator train`` runs it) against
``benchmarks/navigator_peer.py`` (PureJaxRL's shape: the whole of ``--navigator-updates``
updates in one jitted ``lax.scan``) at the navigator's default settings, on the same env, maps
and network. ``--write`` puts that table into its own section of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
if str(_HERE) not in sys.path:
    sys.path.insert(0, str(_HERE))

from common import load_average, machine_line, md_table, update_section, versions_line  # noqa: E402

OPEN_8X8 = "\n".join(["." * 7 + "G"] + ["." * 8] * 6 + ["S" + "." * 7]) + "\n"


def _median_rate(run, steps: int, repeats: int) -> float:
    import jax

    jax.block_until_ready(run(0))  # compile and warm up
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(i + 1))
        times.append(time.perf_counter() - t0)
    return steps / statistics.median(times)


def gridnav_rate(grid_map, num_envs: int, num_steps: int, repeats: int) -> float:
    import jax
    from env_throughput import make_rollout

    from gridnav.world.env import GridNavEnv, WorldConfig

    env = GridNavEnv.for_map(grid_map)
    params = env.make_params(grid_map, WorldConfig())
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(jax.random.key(0), num_envs), params
    )
    rollout = make_rollout(env, params, num_envs, num_steps)
    return _median_rate(
        lambda i: rollout(jax.random.key(i), obs, state), num_envs * num_steps, repeats
    )


def navix_rate(num_envs: int, num_steps: int, repeats: int) -> float | None:
    try:
        import navix as nx
    except ModuleNotFoundError:
        return None
    import jax

    env = nx.make("Navix-Empty-8x8-v0")
    timestep = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), num_envs))

    def draw(key):
        return jax.random.randint(key, (num_envs,), 0, 7)

    @jax.jit
    def rollout(key, timestep):
        # the next step's actions in the carry, drawn once per step (as gridnav's rollout does)
        def body(carry, key):
            ts, actions = carry
            return (jax.vmap(env.step)(ts, actions), draw(key)), None

        first, key = jax.random.split(key)
        (out, _), _ = jax.lax.scan(body, (timestep, draw(first)), jax.random.split(key, num_steps))
        return out

    return _median_rate(
        lambda i: rollout(jax.random.key(i), timestep), num_envs * num_steps, repeats
    )


def _example():
    path = _HERE.parent / "examples" / "gymnax_ppo.py"
    spec = importlib.util.spec_from_file_location("gymnax_ppo", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["gymnax_ppo"] = module
    spec.loader.exec_module(module)
    return module


def ppo_seconds(experiments: int, updates: int, repeats: int) -> tuple[float, float]:
    """(gridnav PPO, gymnax-style PPO): median seconds for ``updates`` iterations."""
    import jax

    from gridnav.agents.ppo import PPO, PPOConfig
    from gridnav.experiments import runner
    from gridnav.world.env import GridNavEnv, WorldConfig
    from gridnav.world.maps import paper_map

    grid_map = paper_map()
    env = GridNavEnv.for_map(grid_map)
    c = PPOConfig()
    learner = PPO(env, c)
    params = env.make_params(grid_map, WorldConfig(), discount=c.gamma)
    # episodes enough that no experiment finishes within the measured updates
    chunk = runner.make_chunk(learner, updates)

    def fresh():  # the chunk consumes (donates) its state: a new one for every run
        return jax.block_until_ready(runner.init_states(learner, params, experiments, 10_000, 0))

    compiled = chunk.lower(fresh(), params).compile()
    ours = []
    for _ in range(repeats + 1):
        state = fresh()
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(state, params))
        ours.append(time.perf_counter() - t0)

    ppo = _example()
    config = {
        **ppo.CONFIG,
        "LR": c.lr,
        "NUM_ENVS": 1,
        "NUM_STEPS": c.n_steps,
        "TOTAL_TIMESTEPS": c.n_steps * updates,
        "UPDATE_EPOCHS": c.epochs,
        "NUM_MINIBATCHES": c.minibatches,
        "GAMMA": c.gamma,
        "GAE_LAMBDA": c.gae_lambda,
        "CLIP_EPS": c.clip_eps,
        "ENT_COEF": c.ent_coef,
        "VF_COEF": c.vf_coef,
        "MAX_GRAD_NORM": c.max_grad_norm,
        "ANNEAL_LR": False,
    }
    _, _, _, train = ppo.make_train(config)
    batched = jax.jit(jax.vmap(train)).lower(jax.random.split(jax.random.key(0), experiments))
    program = batched.compile()
    theirs = []
    for i in range(repeats + 1):
        keys = jax.random.split(jax.random.key(i), experiments)
        t0 = time.perf_counter()
        jax.block_until_ready(program(keys))
        theirs.append(time.perf_counter() - t0)
    return statistics.median(ours[1:]), statistics.median(theirs[1:])


def navigator_rates(updates: int, repeats: int, **given) -> dict:
    """Env steps per second of training: gridnav's navigator trainer and the PureJaxRL-style
    peer, both compiled first and then timed in alternating rounds (gridnav, peer, gridnav,
    ...), so a change in the machine's load falls on both sides alike. Returns each side's
    median rate, every round's rates, and the median of the rounds' ratios."""
    import jax
    from navigator_peer import make_train

    from gridnav.agents.navigator import NavigatorConfig, make_trainer

    config = NavigatorConfig(updates=updates, **given)
    init, update = make_trainer(config)
    step = jax.jit(update)
    state = jax.block_until_ready(jax.jit(init)(jax.random.key(0)))
    jax.block_until_ready(step(state))  # compiled
    train = jax.jit(make_train(config, updates))
    jax.block_until_ready(train(jax.random.key(0)))  # compiled

    def ours():
        s = state
        for _ in range(updates):
            s, _ = step(s)
        return s

    steps = config.envs * config.n_steps * updates
    rounds = {"gridnav": [], "peer": []}
    for i in range(repeats):
        for name, call in (("gridnav", ours), ("peer", lambda i=i: train(jax.random.key(i + 1)))):
            t0 = time.perf_counter()
            jax.block_until_ready(call())
            rounds[name].append(steps / (time.perf_counter() - t0))
    ratios = [g / p for g, p in zip(rounds["gridnav"], rounds["peer"], strict=True)]
    return {
        "gridnav": statistics.median(rounds["gridnav"]),
        "peer": statistics.median(rounds["peer"]),
        "rounds": rounds,
        "ratio": statistics.median(ratios),
        "ratios": ratios,
    }


def navigator_main(args) -> None:
    rates = navigator_rates(args.navigator_updates, args.repeats)
    peer = rates["peer"]
    rounds = lambda name: ", ".join(f"{r:,.0f}" for r in rates["rounds"][name])  # noqa: E731
    rows = [
        ["gridnav navigator trainer (jitted update per call)", f"{rates['gridnav']:,.0f}",
         rounds("gridnav"), f"{rates['ratio']:.2f}x"],
        ["PureJaxRL-style peer (benchmarks/navigator_peer.py, one scan)", f"{peer:,.0f}",
         rounds("peer"), "1.00x"],
    ]  # fmt: skip
    headers = ["navigator training", "median env steps / s", "rounds", "/ peer"]
    table = md_table(headers, rows)
    ratios = ", ".join(f"{r:.2f}" for r in rates["ratios"])
    body = "\n".join(
        [
            "## The navigator's trainer beside a PureJaxRL-style PPO",
            "",
            f"`python benchmarks/vs_jax_peers.py --navigator --navigator-updates "
            f"{args.navigator_updates} --repeats {args.repeats}{' --write' if args.write else ''}"
            "`: env steps per second of training at the navigator's default settings (128 "
            "worlds x 64 steps an update, 4 epochs x 4 minibatches), compile excluded; the same "
            "env, maps and network on both sides (see the script's docstring). The two sides "
            "run in alternating rounds; `/ peer` is the median of the rounds' ratios "
            f"({ratios}).",
            "",
            table,
            "",
            f"{machine_line()}. Load average at the end: {load_average()}. {versions_line()}.",
        ]
    )
    print(body)
    if args.write:
        update_section(_HERE.parent / "BENCHMARKS.md", "vs-jax-peers-navigator", body)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="1,100,10000")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--ppo-updates", type=int, default=20)
    parser.add_argument("--ppo-experiments", type=int, default=100)
    parser.add_argument("--write", action="store_true", help="update BENCHMARKS.md")
    parser.add_argument("--navigator", action="store_true", help="only the navigator's table")
    parser.add_argument("--navigator-updates", type=int, default=10)
    args = parser.parse_args(argv)
    if args.navigator:
        return navigator_main(args)

    from gridnav.world.mapfiles import parse_ascii
    from gridnav.world.maps import paper_map

    open_map = parse_ascii(OPEN_8X8, name="open-8x8")
    rows = []
    for n in [int(x) for x in args.envs.split(",") if x]:
        steps = max(50, 1_000_000 // n)
        ours = gridnav_rate(open_map, n, steps, args.repeats)
        paper = gridnav_rate(paper_map(), n, steps, args.repeats)
        theirs = navix_rate(n, steps, args.repeats)
        rows.append(
            [
                f"{n:,}",
                f"{ours / 1e6:.2f}",
                f"{paper / 1e6:.2f}",
                "not installed" if theirs is None else f"{theirs / 1e6:.2f}",
                "-" if theirs is None else f"{ours / theirs:.1f}x",
            ]
        )
        print(rows[-1], flush=True)
    env_table = md_table(
        [
            "envs",
            "gridnav open 8x8 (M steps/s)",
            "gridnav paper map (M steps/s)",
            "navix Empty-8x8 (M steps/s)",
            "gridnav / navix",
        ],
        rows,
    )
    ours_s, theirs_s = ppo_seconds(args.ppo_experiments, args.ppo_updates, args.repeats)
    ppo_table = md_table(
        [
            "PPO, paper map",
            f"seconds for {args.ppo_updates} updates x {args.ppo_experiments} experiments",
        ],
        [
            ["gridnav (runner.make_chunk)", f"{ours_s:.2f}"],
            ["PureJaxRL-style, gymnax API (examples/gymnax_ppo.py)", f"{theirs_s:.2f}"],
            ["ratio gridnav / gymnax-style", f"{ours_s / theirs_s:.2f}x"],
        ],
    )
    print()
    print(env_table)
    print()
    print(ppo_table)
    if args.write:
        body = "\n".join(
            [
                "## Side by side with JAX peers",
                "",
                f"`python benchmarks/vs_jax_peers.py --envs {args.envs} --repeats {args.repeats} "
                f"--ppo-updates {args.ppo_updates} --ppo-experiments {args.ppo_experiments} "
                "--write`: env steps per second of random actions in one jitted scan "
                "(vmapped, auto-reset, median; compile excluded), and PPO seconds at equal "
                "settings (see the script's docstring for what is equal and what is not).",
                "",
                env_table,
                "",
                ppo_table,
                "",
                f"{machine_line()}. Load average at the end: {load_average()}. "
                f"{versions_line(('navix', 'gymnax'))}.",
            ]
        )
        update_section(_HERE.parent / "BENCHMARKS.md", "vs-jax-peers", body)


if __name__ == "__main__":
    main()
