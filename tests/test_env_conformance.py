"""dm_env's conformance checks (`test_utils.EnvironmentTestMixin`) on every registered task."""

from __future__ import annotations

import unittest

import dm_env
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


def test_the_conformance_cases_cover_every_task_and_can_fail() -> None:
    """The mixin really runs against our tasks: a task whose reward breaks its spec fails it."""
    cases = [v for v in globals().values()
             if isinstance(v, type) and issubclass(v, test_utils.EnvironmentTestMixin)]
    assert len(cases) == len(flock_mj.ALL_TASKS)

    class Broken(test_utils.EnvironmentTestMixin, unittest.TestCase):
        def make_object_under_test(self) -> flock_mj.FlockEnvironment:
            env = flock_mj.load("navigate_open", {"random": 0})
            env.reward_spec = lambda: dm_env.specs.Array((99,), float)  # type: ignore[method-assign]
            return env

    result = unittest.TestResult()
    unittest.defaultTestLoader.loadTestsFromTestCase(Broken).run(result)
    assert result.failures or result.errors
