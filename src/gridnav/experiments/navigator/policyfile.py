"""A navigator policy on disk: the network's arrays plus a JSON header of what it observes.

One ``.npz`` (plain arrays, read with ``allow_pickle=False``): ``params/<layer>/<w|b>`` and
``__header__``, a JSON text holding the format, the observation and action spec of the world it
was trained for (:meth:`gridnav.world.navworld.NavWorld.spec`), the network's shape and the
training config. Loading checks the header before anything acts, so a policy from another
observation or action set is refused in one line that names the differing field.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT = "gridnav-navigator"
VERSION = 1
LAYERS = ("conv1", "conv2", "dense", "policy", "value")


@dataclass(frozen=True)
class NavigatorPolicy:
    """A loaded policy: its parameters (NumPy arrays) and header."""

    params: dict
    header: dict
    path: Path | None = None

    @property
    def spec(self) -> dict:
        return self.header["spec"]

    @property
    def planner_assisted(self) -> bool:
        return bool(self.spec["subgoal"])

    def world(self, canvas: int):
        """The :class:`~gridnav.world.navworld.NavWorld` this policy acts in, on ``canvas``."""
        from gridnav.world.navworld import NavWorld

        s = self.spec
        return NavWorld(
            canvas,
            s["radius"],
            s["sense_radius"],
            s["heading"],
            s["subgoal"],
            self.header["network"]["sweeps"],
            s["subgoal_ties"],
        )

    def check(self, spec: dict) -> None:
        """Refuse (ValueError, one line) if ``spec`` differs from the policy's in any field."""
        for key in sorted(set(spec) | set(self.spec)):
            if spec.get(key) != self.spec.get(key):
                raise ValueError(
                    f"policy: {self.path or 'the policy'} was trained for {key} "
                    f"{self.spec.get(key)!r}, this world has {spec.get(key)!r}"
                )


def save(path: Path, params: dict, spec: dict, network: dict, config: dict) -> Path:
    """Write a policy file atomically."""
    from gridnav import runfolder

    header = {
        "format": FORMAT,
        "version": VERSION,
        "spec": spec,
        "network": network,
        "config": config,
    }
    arrays = {"__header__": np.array(json.dumps(header, sort_keys=True))}
    for layer in LAYERS:
        for part in ("w", "b"):
            arrays[f"params/{layer}/{part}"] = np.asarray(params[layer][part], np.float32)
    return runfolder.write_npz(Path(path), arrays)


def load(path) -> NavigatorPolicy:
    """Read and check a policy file (a ValueError naming the file and the problem)."""
    from gridnav import runfolder

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"policy: {path} is not a file")
    arrays = runfolder.read_npz(path, "policy")
    try:
        header = json.loads(str(arrays.pop("__header__")))
    except (KeyError, ValueError):
        raise ValueError(
            f"policy: {path} has no navigator header; allowed a file written by "
            "`gridnav navigator train`"
        ) from None
    if header.get("format") != FORMAT or header.get("version") != VERSION:
        raise ValueError(
            f"policy: {path} is format {header.get('format')!r} version "
            f"{header.get('version')!r}, allowed {FORMAT!r} version {VERSION}"
        )
    params = {}
    for layer in LAYERS:
        params[layer] = {}
        for part in ("w", "b"):
            name = f"params/{layer}/{part}"
            if name not in arrays:
                raise ValueError(f"policy: {path} lacks the array {name}")
            params[layer][part] = arrays[name]
    from gridnav.agents.navigator_net import conv_out

    spec, network = header["spec"], header["network"]
    from gridnav.agents.navigator_config import ADDED_FIELDS

    for field, before in ADDED_FIELDS.items():  # a file from before the field behaves so
        spec.setdefault(field, before)
    side = 2 * spec["radius"] + 1
    flat = conv_out(side) ** 2 * network["conv"][1] + spec["observation_size"] - 4 * side * side
    if params["dense"]["w"].shape != (flat, network["hidden"]):
        raise ValueError(
            f"policy: {path} has a dense layer of shape "
            f"{params['dense']['w'].shape}, its header says {(flat, network['hidden'])}"
        )
    return NavigatorPolicy(params, header, path)


def packaged() -> Path:
    """The pretrained policy shipped inside the package."""
    return Path(__file__).resolve().parents[2] / "policies" / "navigator.npz"
