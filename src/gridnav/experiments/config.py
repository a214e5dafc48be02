"""The study's configuration: what map, what world, which methods, how many experiments.

Every part is a frozen, validated dataclass; ``StudyConfig.to_dict`` is what ``config.json``
holds and ``StudyConfig.from_dict`` reads it back (unknown keys are refused with a suggestion).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

from gridnav import validation as v
from gridnav.agents.registry import config_class, default_methods, learner_names, method_names
from gridnav.world.config import OBSERVATION_MODES, WorldConfig, oracles_of

# Above this estimated training-state size a run is refused before it starts.
MAX_STATE_BYTES = 8 * 1024**3
MAX_EXPERIMENTS = 100_000
MAX_EPISODES = 1_000_000


@dataclass(frozen=True)
class ProtocolConfig:
    """The paper's protocol: N independent experiments of M episodes each."""

    experiments: int = 100
    """Independent experiments per learner (N)."""
    episodes: int = 500
    """Episodes per experiment (M); an experiment stops learning when its M-th ends."""
    seed: int = 0
    """Base seed; experiment i uses fold_in(key(seed), i)."""

    def __post_init__(self):
        v.positive_int("experiments", self.experiments, MAX_EXPERIMENTS)
        v.positive_int("episodes", self.episodes, MAX_EPISODES)
        v.nonnegative_int("seed", self.seed)


def _default_algo_configs():
    return {name: config_class(name)() for name in learner_names()}


@dataclass(frozen=True)
class StudyConfig:
    """Everything a run needs; ``config.json`` of a run folder."""

    map: str = "paper"
    """Map spec: `paper`, a bundled map, `random:SEED[:WxH]`, `family:NAME:WxH:SEED[:k=v,...]`,
    a MovingAI `PATH.map[#N]` (read by its header) or `movingai:PATH.map[#N]`, an ASCII .txt
    or a ROS .yaml."""
    connectivity: int = 4
    """4- or 8-connected moves."""
    observation: str = "local"
    """Observation encoding: `local` (position, goal offset, 8 neighbour sensors), `onehot`
    (the cell index) or `grid` (ORACLE: an image of the whole obstacle map)."""
    methods: tuple[str, ...] = field(default_factory=default_methods)
    """Learners and planners to run."""
    world: WorldConfig = field(default_factory=WorldConfig)
    """Reward and episode settings."""
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    """Experiments, episodes, seed."""
    algos: dict = field(default_factory=_default_algo_configs)
    """Per-learner hyper-parameters, by learner name."""
    given: frozenset = field(default=frozenset(), compare=False, repr=False)
    """Dotted names (``world.max_steps``, ``dqn.gamma``) of the settings the user gave: the
    keys of the dict :meth:`from_dict` read (a config file, the command line's options). The
    map's rule (``gridnav.experiments.scaling``) fills the settings it scales that are neither
    given nor changed from their class default. Not saved: ``config.json`` holds the resolved
    values, so a run's config.json, read back, gives them all."""

    def __post_init__(self):
        if not isinstance(self.map, str) or not self.map:
            raise ValueError(f"map: got {self.map!r}, allowed a map name or file path")
        if self.connectivity not in (4, 8) or isinstance(self.connectivity, bool):
            raise ValueError(f"connectivity: got {self.connectivity!r}, allowed 4 or 8")
        v.choice("observation", self.observation, OBSERVATION_MODES)
        if self.world.heading and self.observation != "local":
            raise ValueError(
                f"heading: got true with observation {self.observation!r}, allowed with the "
                "local observation only"
            )
        methods = tuple(self.methods)
        if not methods:
            raise ValueError(
                "methods: got none, allowed one or more of " + ", ".join(method_names())
            )
        for m in methods:
            v.choice("algos", m, method_names())
        if len(set(methods)) != len(methods):
            raise ValueError(f"methods: got {list(methods)}, allowed each method at most once")
        object.__setattr__(self, "methods", methods)
        given = self.given
        if not isinstance(given, set | frozenset | tuple | list) or not all(
            isinstance(g, str) for g in given
        ):
            raise ValueError(f"given: got {self.given!r}, allowed dotted setting names")
        object.__setattr__(self, "given", frozenset(self.given))
        algos = _default_algo_configs()
        for name, cfg in dict(self.algos).items():
            v.choice("algos", name, learner_names())
            cls = config_class(name)
            if isinstance(cfg, dict):
                cfg = v.from_dict(cls, cfg, where=name)
            if not isinstance(cfg, cls):
                raise ValueError(f"algos.{name}: got {cfg!r}, allowed a {cls.__name__}")
            algos[name] = cfg
        object.__setattr__(self, "algos", algos)
        for name in self.learners:  # checked here, so a refusal comes before any training
            if getattr(algos[name], "relabel", False) and self.world.potential != "belief":
                raise ValueError(
                    f"{name}.relabel: got true with potential {self.world.potential!r}, allowed "
                    "only with the belief potential (a fixed potential's stored terms never go "
                    "stale)"
                )
        warmup, episodes = self.world.turn_warmup, self.protocol.episodes
        if warmup and warmup >= episodes:
            raise ValueError(
                f"turn_warmup: got {warmup}, allowed fewer than the protocol's {episodes} "
                "episodes (otherwise no episode pays the full turn cost)"
            )

    @property
    def oracles(self) -> tuple[str, ...]:
        """What the learners are given beyond the information rule (their own position, the
        goal's position, their own sensors): empty for an honest study."""
        return oracles_of(self.world, self.observation)

    @property
    def learners(self) -> tuple[str, ...]:
        """The methods that are trained."""
        return tuple(m for m in self.methods if m in learner_names())

    @property
    def planners(self) -> tuple[str, ...]:
        """The methods that are planned."""
        return tuple(m for m in self.methods if m not in learner_names())

    def to_dict(self) -> dict:
        """A JSON-ready nested dict (tuples become lists)."""
        d = dataclasses.asdict(self)
        del d["given"]  # what the user named is not a setting (the manifest's scaling says it)
        d["methods"] = list(self.methods)
        d["algos"] = {k: dataclasses.asdict(c) for k, c in self.algos.items()}
        return json.loads(json.dumps(d))

    @classmethod
    def from_dict(cls, data: dict) -> StudyConfig:
        """Inverse of :meth:`to_dict`; unknown keys are refused with the nearest valid one."""
        if not isinstance(data, dict):
            raise ValueError(f"config: got {type(data).__name__}, allowed a table of settings")
        data = dict(data)
        if "given" in data:
            raise ValueError(
                "given: not a setting; the settings a config names are the ones it gives"
            )
        given = _given_names(data)
        names = [f.name for f in dataclasses.fields(cls) if f.name != "given"]
        for key in data:
            if key not in names:
                v.from_dict(cls, {key: None})
        if "world" in data:
            data["world"] = v.from_dict(WorldConfig, data["world"], "world")
        if "protocol" in data:
            data["protocol"] = v.from_dict(ProtocolConfig, data["protocol"], "protocol")
        if "algos" in data:
            if not isinstance(data["algos"], dict):
                raise ValueError(
                    f"algos: got {data['algos']!r}, allowed a table of learner -> settings"
                )
            algos = {}
            for name, cfg in data["algos"].items():
                v.choice("algos", name, learner_names())
                if not isinstance(cfg, dict):
                    raise ValueError(f"algos.{name}: got {cfg!r}, allowed a table of settings")
                cfg = dict(cfg)
                if isinstance(cfg.get("hidden"), list):  # TOML and JSON have no tuples
                    cfg["hidden"] = tuple(cfg["hidden"])
                algos[name] = v.from_dict(config_class(name), cfg, name)
            data["algos"] = algos
        if "methods" in data:
            methods = data["methods"]
            if not isinstance(methods, list | tuple) or not all(
                isinstance(m, str) for m in methods
            ):
                raise ValueError(
                    f"methods: got {methods!r}, allowed a list of " + ", ".join(method_names())
                )
            data["methods"] = tuple(methods)
        return cls(**data, given=given)

    def fingerprint(self) -> str:
        """A short hash of the resolved config: equal configs, equal fingerprints."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def diff(self, other: StudyConfig) -> list[str]:
        """Dotted names of the fields that differ from ``other``."""
        a, b = flatten(self.to_dict()), flatten(other.to_dict())
        return sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))


def _given_names(data: dict) -> frozenset:
    """The dotted names of the world, protocol and learner settings a config dict names
    (learners by their own name: ``dqn.gamma``, as the command line's ``--dqn.gamma``)."""
    names = set()
    for part in ("world", "protocol"):
        if isinstance(data.get(part), dict):
            names |= {f"{part}.{k}" for k in data[part]}
    algos = data.get("algos")
    for learner, cfg in algos.items() if isinstance(algos, dict) else ():
        if isinstance(cfg, dict):
            names |= {f"{learner}.{k}" for k in cfg}
    return frozenset(names)


def flatten(d: dict, prefix: str = "") -> dict:
    """A nested config dict as ``{"world.shaping": 0.2, ...}`` (dotted names of the leaves)."""
    out = {}
    for k, val in d.items():
        if isinstance(val, dict):
            out.update(flatten(val, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = val
    return out


MAX_CONFIG_BYTES = 1024 * 1024


def read_config_file(path) -> dict:
    """A study config as a dict from a ``.toml`` or ``.json`` file (1 MiB at most)."""
    import tomllib
    from pathlib import Path

    path = Path(path)
    try:
        exists, is_file = path.exists(), path.is_file()
    except OSError as e:  # a name the OS refuses (too long, say)
        raise ValueError(f"config: {path} cannot be read ({e.strerror})") from None
    if not exists:
        raise ValueError(f"config: {path} does not exist")
    if not is_file:
        raise ValueError(f"config: {path} is not a file")
    if path.stat().st_size > MAX_CONFIG_BYTES:
        raise ValueError(f"config: {path} is larger than {MAX_CONFIG_BYTES} bytes")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"config: {path} is not UTF-8 text") from None
    if path.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"config: {path} does not parse as TOML ({e})") from None
    elif path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"config: {path} does not parse as JSON ({e})") from None
    else:
        raise ValueError(f"config: {path} has suffix {path.suffix!r}, allowed .toml or .json")
    if not isinstance(data, dict):
        raise ValueError(f"config: {path} holds a {type(data).__name__}, allowed a table")
    return data
