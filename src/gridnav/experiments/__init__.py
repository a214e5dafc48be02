"""Experiments: configs, the batched runner and its checkpoints, studies, evaluation, scenarios
and sweeps. Imports every layer below it."""
