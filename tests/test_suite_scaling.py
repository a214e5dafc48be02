"""A suite gives each map the settings `gridnav train --map SPEC` would: its scaled defaults
where the suite does not set them, and batches only maps whose settings agree."""

from __future__ import annotations

import dataclasses

from gridnav.experiments import suite_jobs
from gridnav.experiments.config import ProtocolConfig, StudyConfig
from gridnav.experiments.scaling import scaled_config
from gridnav.experiments.suite import SuiteConfig, resolve_maps, shape_groups
from gridnav.world.mapfiles import load_map

OPEN, MAZE, SMALL = "family:random:20x20:1:density=0.1", "family:maze:20x20:0", "paper"


def _suite(study=None) -> SuiteConfig:
    study = study or StudyConfig(methods=("dqn", "qlearning"), protocol=ProtocolConfig(2, 5, 0))
    return SuiteConfig(maps=(OPEN, MAZE, SMALL), study=study, name="scaling")


def test_each_map_gets_the_settings_train_would_give_it():
    config = _suite()
    resolved = suite_jobs.resolved_configs(config, resolve_maps(config))
    for m in resolve_maps(config):
        alone, record = scaled_config(dataclasses.replace(config.study, map=m.spec), m.grid_map)
        assert resolved[m.folder][0] == alone
        assert resolved[m.folder][1] == record
    paper = resolved[resolve_maps(config)[2].folder][0]
    assert paper.algos == StudyConfig().algos  # the paper map keeps the defaults
    maze = resolved[resolve_maps(config)[1].folder][0]
    assert maze.algos["dqn"] != paper.algos["dqn"]  # a 20x20 maze's rule is not the paper's


def test_maps_of_one_shape_batch_only_when_their_settings_agree():
    config = _suite()
    maps = resolve_maps(config)
    resolved = suite_jobs.resolved_configs(config, maps)
    jobs = suite_jobs.make_jobs(config, shape_groups(maps), resolved)
    by_label = {j.label: [m.spec for m in j.maps] for j in jobs}
    # the open map (area 4, reach 2) and the maze (area 2.5, reach 5) get other DQN settings
    assert resolved[maps[0].folder][0].algos["dqn"].buffer_size == 40_000
    assert resolved[maps[1].folder][0].algos["dqn"].buffer_size == 25_000
    assert by_label == {
        "dqn-20x20-c4": [OPEN],
        "dqn-20x20-c4-2": [MAZE],
        # the table keeps its hyper-parameters, but the maze's reward is the sparse one
        # (its share of misleading cells is above the rule's threshold): two batches
        "qlearning-20x20-c4": [OPEN],
        "qlearning-20x20-c4-2": [MAZE],
        "dqn-10x10-c4": [SMALL],
        "qlearning-10x10-c4": [SMALL],
    }
    for job in jobs:
        for m in job.maps:
            assert resolved[m.folder][0].algos[job.learner] == job.study.algos[job.learner]


def test_a_setting_the_suite_gives_is_kept_on_every_map():
    base = StudyConfig.from_dict(
        {
            "methods": ["dqn"],
            "protocol": {"experiments": 2, "episodes": 5},
            "algos": {"dqn": {"gamma": 0.9}},
        }
    )
    config = _suite(base)
    resolved = suite_jobs.resolved_configs(config, resolve_maps(config))
    for study, record in resolved.values():
        assert study.algos["dqn"].gamma == 0.9
        sources = {s["name"]: s["source"] for s in record["settings"]}
        assert sources["dqn.gamma"] == "user"


def test_suite_options_are_given_and_the_rest_follow_the_map():
    from gridnav.cli import _suite_config, build_parser

    args = build_parser().parse_args(["suite", "--dqn.gamma", "0.9", "--experiments", "3"])
    config = _suite_config(args)
    assert "dqn.gamma" in config.study.given and "protocol.experiments" in config.study.given
    assert "dqn.buffer_size" not in config.study.given
    maze = load_map(MAZE)
    study, record = scaled_config(dataclasses.replace(config.study, map=MAZE), maze)
    sources = {s["name"]: s["source"] for s in record["settings"]}
    assert sources["dqn.gamma"] == "user" and study.algos["dqn"].gamma == 0.9
    assert sources["dqn.buffer_size"] == "rule"


def test_a_misleading_map_trains_the_episodes_the_rule_gives_it(monkeypatch, tmp_path):
    # the suite names no episodes: the maze (misleading) gets twice the default, the open map
    # the default, and a batch never mixes the two
    from gridnav.experiments.scaling import SPARSE_EPISODES

    study = StudyConfig.from_dict({"methods": ["qlearning"], "protocol": {"experiments": 2}})
    config = _suite(study)
    maps = resolve_maps(config)
    resolved = suite_jobs.resolved_configs(config, maps)
    jobs = suite_jobs.make_jobs(config, shape_groups(maps), resolved)
    episodes = {j.maps[0].spec: j.study.protocol.episodes for j in jobs}
    default = ProtocolConfig().episodes
    assert episodes == {OPEN: default, MAZE: SPARSE_EPISODES * default, SMALL: default}
    trained = {}

    def fake_batch(learner, batch_maps, world, n, m, **_):
        trained[batch_maps[0].spec] = (n, m, world.potential)
        return []

    monkeypatch.setattr(suite_jobs, "train_batch", fake_batch)
    suite_jobs.train_jobs(jobs, tmp_path, False, 0, 1000)
    assert trained[MAZE] == (2, SPARSE_EPISODES * default, "none")
    assert trained[OPEN] == (2, default, "manhattan")


def _jobs_of(config):
    maps = resolve_maps(config)
    resolved = suite_jobs.resolved_configs(config, maps)
    return maps, resolved, suite_jobs.make_jobs(config, shape_groups(maps), resolved)


def test_the_memory_check_counts_the_batches_that_train_at_once(monkeypatch):
    from gridnav.experiments import preflight, suite
    from gridnav.world.env import GridNavEnv

    study = StudyConfig(methods=("dqn",), protocol=ProtocolConfig(4, 5, 0))
    config = SuiteConfig(maps=(OPEN, MAZE, SMALL), study=study, name="memory")
    maps, resolved, jobs = _jobs_of(config)
    need = {}
    for job in jobs:
        env = GridNavEnv.for_world(job.maps[0].grid_map, job.study.world, job.study.observation)
        need[job.label] = preflight.batch_state_bytes(
            job.study, "dqn", env.observation_size, len(job.maps)
        )
    largest = sorted(need.values(), reverse=True)
    # one batch at a time: the largest batch is the peak, and it fits exactly
    monkeypatch.setenv("GRIDNAV_WORKERS", "1")
    monkeypatch.setattr(preflight, "MAX_STATE_BYTES", largest[0])
    monkeypatch.setattr(preflight, "machine_bytes", lambda: None)
    suite._check_suite(config, maps, jobs, resolved, lambda _: None)
    # two at a time: the two largest batches together no longer fit, and the line says so
    monkeypatch.setenv("GRIDNAV_WORKERS", "2")
    try:
        suite._check_suite(config, maps, jobs, resolved, lambda _: None)
    except ValueError as err:
        line = str(err)
    else:
        raise AssertionError("two batches over the limit were not refused")
    assert line.startswith("experiments: the 2 largest batches") and "GiB of training state" in line
    assert "GRIDNAV_WORKERS=1" in line
    assert "--experiments or --dqn.buffer_size" in line
    monkeypatch.setattr(preflight, "MAX_STATE_BYTES", largest[0] + largest[1])
    suite._check_suite(config, maps, jobs, resolved, lambda _: None)
