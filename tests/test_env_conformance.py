"""dm_env's conformance checks (`test_utils.EnvironmentTestMixin`) on every registered task."""

from __future__ import annotations

import unittest

from dm_env import test_utils

import flock_mj


def _conformance_case(name: str) -> type[unittest.TestCase]:
    class Case(test_utils.EnvironmentTestMixin, unittest.TestCase):
        def make_object_under_test(self) -> flock_mj.FlockEnvironment:
            return flock_mj.load(name, {"random": 0})

    return Case


# One TestCase class per task, e.g. `TestConformanceNavigateOpen`, collected by pytest.
for _name in flock_mj.ALL_TASKS:
    _class_name = "TestConformance" + "".join(part.title() for part in _name.split("_"))
    _case = _conformance_case(_name)
    _case.__name__ = _case.__qualname__ = _class_name
    globals()[_class_name] = _case
del _name, _class_name, _case


def test_every_task_has_a_conformance_case() -> None:
    names = {n for n, v in globals().items()
             if isinstance(v, type) and issubclass(v, test_utils.EnvironmentTestMixin)}
    assert len(names) == len(flock_mj.ALL_TASKS) >= 2
