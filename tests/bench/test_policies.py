"""Policy specs of the runner, and a shared model acting in an env with another number of slots."""

import dataclasses

import pytest

from baselines.bench import policies
from baselines.bench.runner import run_task
from baselines.bench.tasks import load_task

SHIPPED = "baselines/pretrained/ppo_shared_s2"  # trained with one neighbour slot


def _with_kwargs(task, **kw):
    return dataclasses.replace(task, env={**task.env, "kwargs": {**task.env["kwargs"], **kw}})


def test_a_model_on_padded_slots_acts_exactly_as_on_its_own_layout():
    task = load_task("nominal-v1")
    seeds = task.seeds("test")[:4]
    padded = _with_kwargs(task, neighbour_slots=2)
    assert padded.config().neighbour_slots == 2 and task.config().neighbour_slots == 1
    assert run_task(task, SHIPPED, seeds=seeds)["episodes"] == run_task(padded, SHIPPED, seeds=seeds)["episodes"]


def test_a_model_that_cannot_see_every_neighbour_is_refused():
    task = load_task("switching-graph-v1")  # two in-neighbours over the schedule; the model has one slot
    with pytest.raises(policies.ModelDoesNotFit, match="neighbour_slots=1.*neighbour_slots=2"):
        run_task(task, SHIPPED, seeds=task.seeds("test")[:2])


@pytest.mark.parametrize("spec, kind", [("zero", "zero"), ("random:4", "random"), ("controller:rl:lESO", "controller"),
                                        ("sb3:" + SHIPPED, "sb3"), (SHIPPED, "sb3"), ("mypkg.mod:make", "factory")])
def test_specs_are_classified(spec, kind):
    assert policies.describe_spec(spec)["kind"] == kind


def not_batched(config, batch_size):
    return object()


class Hold:
    """A batched factory policy: a constant normalized torque."""

    def __init__(self, config, batch_size):
        self.N = config.n_robots

    def act_batch(self, obs):
        return 0.0 * obs[..., :2]


def test_a_factory_must_return_a_batched_policy():
    task = load_task("nominal-v1")
    with pytest.raises(TypeError, match="act_batch"):
        run_task(task, "test_policies:not_batched", seeds=task.seeds("test")[:1])
    zero = run_task(task, "zero", seeds=task.seeds("test")[:2])["episodes"]
    assert run_task(task, "test_policies:Hold", seeds=task.seeds("test")[:2])["episodes"] == zero
