"""A PureJaxRL-style PPO on the navigator's env and network: the peer its trainer is timed against.

Written in PureJaxRL's shape (one ``make_train(config)`` returning ``train(rng)``, a
``lax.scan`` over updates whose body collects a rollout with ``lax.scan``, computes GAE, and
scans epochs of shuffled minibatches), with PureJaxRL's loss: the clipped surrogate with
advantages normalised per minibatch, a clipped value loss and the entropy bonus, one Adam with
global-norm clipping and a linearly annealed rate. The env and the network are gridnav's own
(:class:`~gridnav.world.navworld.NavWorld` on maps drawn on device, the navigator's CNN), with
the navigator's map queue: fresh maps at every update, an ended episode going on with its
world's next map. What the peer leaves out is what gridnav's trainer adds: the planner's move
at every step for the imitation term, and the value of the true next observation at a
time-out (PureJaxRL bootstraps nothing there). ``benchmarks/vs_jax_peers.py --navigator``
times both side by side.
"""

from __future__ import annotations


def make_train(config, num_updates: int):
    """``train(rng) -> (params, mean episode return per update)``: ``num_updates`` PPO updates
    of ``config.envs`` worlds x ``config.n_steps`` steps (a ``NavigatorConfig``)."""
    import jax
    import jax.numpy as jnp
    import optax

    from gridnav.agents import navigator_net as net
    from gridnav.agents.navigator import draw_stream, time_limit

    world, env_params = config.world, config.params
    E, T, Q = config.envs, config.n_steps, config.queue
    mb_size = E * T // config.minibatches
    schedule = optax.linear_schedule(
        config.lr, 0.0, num_updates * config.epochs * config.minibatches
    )
    tx = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(schedule))

    def fresh_maps(rng):
        maps = draw_stream(rng, config, E * Q)
        return jax.tree.map(lambda x: x.reshape(E, Q, *x.shape[1:]), maps)

    def env_reset(maps, idx):
        m = jax.tree.map(lambda x: x[jnp.arange(E), idx % Q], maps)
        limit = time_limit(m.size, config.steps_per_cell)
        return jax.vmap(world.reset)(m.obstacles, m.size, m.start, m.goal, m.optimal, limit)

    def train(rng):
        rng, k_net, k_maps = jax.random.split(rng, 3)
        params = net.init(k_net, world.window, world.extras, config.conv, config.hidden)
        opt_state = tx.init(params)
        obsv, env_state = env_reset(fresh_maps(k_maps), jnp.zeros(E, jnp.int32))

        def _update_step(runner_state, unused):
            params, opt_state, env_state, last_obs, rng = runner_state
            rng, k_maps = jax.random.split(rng)
            maps = fresh_maps(k_maps)

            def _env_step(carry, unused):
                env_state, last_obs, idx, rng = carry
                rng, k_act = jax.random.split(rng)
                logits, value = net.apply(params, last_obs, world.window)
                action = jax.random.categorical(k_act, logits)
                log_prob = jax.nn.log_softmax(logits)[jnp.arange(E), action]
                obsv, nxt, reward, term, trunc, _ = jax.vmap(world.step, (0, 0, None))(
                    env_state, action, env_params
                )
                done = term | trunc
                reset_obs, reset_state = env_reset(maps, idx)
                where = lambda a, b: jnp.where(done.reshape(-1, *[1] * (a.ndim - 1)), a, b)  # noqa: E731
                env_state = jax.tree.map(where, reset_state, nxt)
                obsv = where(reset_obs, obsv)
                transition = (done, action, value, reward, log_prob, last_obs)
                return (env_state, obsv, idx + done, rng), transition

            carry = (env_state, last_obs, jnp.zeros(E, jnp.int32), rng)
            (env_state, last_obs, _, rng), traj = jax.lax.scan(_env_step, carry, None, T)
            done, action, value, reward, log_prob, obs = traj
            _, last_val = net.apply(params, last_obs, world.window)

            def _get_advantages(carry, x):
                gae, next_value = carry
                d, v, r = x
                delta = r + config.gamma * next_value * (1 - d) - v
                gae = delta + config.gamma * config.gae_lambda * (1 - d) * gae
                return (gae, v), gae

            _, advantages = jax.lax.scan(
                _get_advantages,
                (jnp.zeros_like(last_val), last_val),
                (done.astype(jnp.float32), value, reward),
                reverse=True,
            )
            targets = advantages + value

            def _update_epoch(update_state, unused):
                params, opt_state, rng = update_state

                def _update_minbatch(train_state, batch):
                    params, opt_state = train_state
                    b_obs, b_action, b_value, b_logp, b_adv, b_target = batch

                    def _loss_fn(params):
                        logits, v = net.apply(params, b_obs, world.window)
                        logp_all = jax.nn.log_softmax(logits)
                        logp = jnp.take_along_axis(logp_all, b_action[:, None], -1)[:, 0]
                        v_clipped = b_value + (v - b_value).clip(-config.clip, config.clip)
                        value_loss = (
                            0.5
                            * jnp.maximum((v - b_target) ** 2, (v_clipped - b_target) ** 2).mean()
                        )
                        ratio = jnp.exp(logp - b_logp)
                        gae = (b_adv - b_adv.mean()) / (b_adv.std() + 1e-8)
                        loss_actor = -jnp.minimum(
                            ratio * gae, jnp.clip(ratio, 1 - config.clip, 1 + config.clip) * gae
                        ).mean()
                        entropy = -(jnp.exp(logp_all) * logp_all).sum(-1).mean()
                        return loss_actor + config.vf_coef * value_loss - config.ent_coef * entropy

                    grads = jax.grad(_loss_fn)(params)
                    updates, opt_state = tx.update(grads, opt_state, params)
                    return (optax.apply_updates(params, updates), opt_state), None

                rng, k_perm = jax.random.split(rng)
                flat = (obs, action, value, log_prob, advantages, targets)
                flat = jax.tree.map(lambda x: x.reshape(E * T, *x.shape[2:]), flat)
                perm = jax.random.permutation(k_perm, E * T)
                minibatches = jax.tree.map(
                    lambda x: x[perm].reshape(config.minibatches, mb_size, *x.shape[1:]), flat
                )
                (params, opt_state), _ = jax.lax.scan(
                    _update_minbatch, (params, opt_state), minibatches
                )
                return (params, opt_state, rng), None

            (params, opt_state, rng), _ = jax.lax.scan(
                _update_epoch, (params, opt_state, rng), None, config.epochs
            )
            metric = (reward * done).sum() / jnp.maximum(done.sum(), 1)
            return (params, opt_state, env_state, last_obs, rng), metric

        runner_state = (params, opt_state, env_state, obsv, rng)
        runner_state, metrics = jax.lax.scan(_update_step, runner_state, None, num_updates)
        return runner_state[0], metrics

    return train
