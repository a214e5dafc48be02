"""gridnav: reinforcement-learning robot navigation on grids.

``import gridnav`` stays light (no JAX, no matplotlib); heavy modules load when used.

Gymnasium ids ``gridnav/GridNav-v0`` and ``gridnav/GridNavPaper-v0`` are registered without
importing gymnasium here: if gymnasium is already loaded they are registered at once, otherwise
right after gymnasium's own import finishes (a one-shot import hook), so
``import gridnav; import gymnasium as gym; gym.make("gridnav/GridNav-v0")`` works in any order.
"""

import sys

__version__ = "0.1.0"

GYM_ENTRY_POINT = "gridnav.world.gym_env:GridNavGymEnv"
GYM_VECTOR_ENTRY_POINT = "gridnav.world.gym_vector:GridNavVectorEnv"
# id -> gymnasium.make keyword defaults (every GridNavGymEnv argument can be overridden there)
GYM_IDS = {
    "gridnav/GridNav-v0": {},
    "gridnav/GridNavPaper-v0": {"map": "paper", "observation": "local", "connectivity": 4},
}


def make(env_id: str = "GridNav-v0", **kwargs):
    """``(env, env_params)``: gridnav's world as a gymnax environment, like ``gymnax.make``.

    Keywords: ``map`` (a spec such as ``"paper"``, ``"maze"``, a file), ``world`` (a
    ``WorldConfig``), ``observation``, or any ``WorldConfig`` field. Needs the ``gymnax`` extra;
    see :mod:`gridnav.world.gymnax_env`.
    """
    try:
        from gridnav.world.gymnax_env import make as make_gymnax
    except ModuleNotFoundError as err:
        if err.name not in ("gymnax", "flax"):
            raise
        raise ModuleNotFoundError(
            f"gridnav.make needs {err.name}: install gridnav's gymnax extra (gridnav[gymnax])"
        ) from None
    return make_gymnax(env_id, **kwargs)


def load(run_dir):
    """The saved run folder ``run_dir`` as a :class:`gridnav.policies.Run`: its config, map and
    trained policies (``gridnav.load(d).policy("dqn", 0).act(obs)``)."""
    from gridnav.experiments.policies import Run

    return Run(run_dir)


def register_envs() -> None:
    """Register gridnav's Gymnasium ids (imports gymnasium; safe to call more than once)."""
    import gymnasium

    for env_id, kwargs in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point=GYM_ENTRY_POINT,
                vector_entry_point=GYM_VECTOR_ENTRY_POINT,
                kwargs=dict(kwargs),
            )


class _RegisterAfterGymnasium:
    """Meta-path finder that wraps gymnasium's loader so :func:`register_envs` runs right after
    ``import gymnasium`` completes; it removes itself on first use."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            spec = find(name, path, target) if find else None
            if spec is not None:
                break
        else:
            return None
        loader = spec.loader
        exec_module = getattr(loader, "exec_module", None)
        if exec_module is None:
            return spec

        def exec_then_register(module):
            exec_module(module)
            try:
                register_envs()
            except Exception as err:  # never break the user's gymnasium import
                import warnings

                warnings.warn(f"gridnav: could not register Gymnasium ids: {err}", stacklevel=2)

        try:
            loader.exec_module = exec_then_register
        except AttributeError:
            return spec
        return spec


if "gymnasium" in sys.modules:
    register_envs()
elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
