"""The device rule: nothing changes on a CPU; on an accelerator a batch is one part and the
navigator steps more worlds (the accelerator is simulated: the backend's name is patched)."""

from __future__ import annotations

import json

import pytest
from conftest import run_cli

from gridnav.experiments import chunks, device
from gridnav.experiments.navigator.commands import config_from_args


def _train_args(*argv):
    from gridnav.cli import build_parser

    return build_parser().parse_args(["navigator", "train", *argv])


@pytest.fixture
def on_gpu(monkeypatch):
    monkeypatch.delenv("GRIDNAV_DEVICE", raising=False)
    monkeypatch.setattr(device, "backend", lambda: "gpu")


def test_on_this_cpu_the_rules_are_the_cpu_s():
    assert device.backend() == "cpu"  # the CI machines have no accelerator
    assert not device.on_accelerator()
    assert [chunks.parts_of(r) for r in (1, 15, 16, 17, 100)] == [1, 1, 2, 1, 2]
    assert config_from_args(_train_args()).envs == 128
    assert config_from_args(_train_args("--envs", "64")).envs == 64


def test_on_an_accelerator_a_batch_is_one_part(on_gpu):
    assert device.on_accelerator()
    assert [chunks.parts_of(r) for r in (1, 16, 100)] == [1, 1, 1]


def test_on_an_accelerator_the_navigator_steps_more_worlds_unless_told(on_gpu):
    assert config_from_args(_train_args()).envs == device.ACCELERATOR_ENVS
    # three families: blocks of six worlds, so 2048 rounds up to 2052
    three = config_from_args(_train_args("--families", "maze,rooms,trap", "--envs", "120"))
    assert three.envs == 120  # explicit wins
    assert device.navigator_envs(6, 128) == 2052
    assert config_from_args(_train_args("--envs", "256")).envs == 256


def test_gridnav_device_cpu_keeps_the_cpu_rules_on_an_accelerator(on_gpu, monkeypatch):
    monkeypatch.setenv("GRIDNAV_DEVICE", "cpu")
    assert chunks.parts_of(100) == 2
    assert config_from_args(_train_args()).envs == 128


def test_doctor_shows_the_device_plan():
    r = run_cli("doctor", "--json")
    assert r.code == 0, r.err
    plan = json.loads(r.out)["device_plan"]
    assert plan == {
        "backend": "cpu",
        "accelerator": False,
        "parts_of_a_batch_of_100": 2,
        "navigator_envs": 128,
    }
