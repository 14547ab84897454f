"""Shared fixtures: every device test runs on the CPU and, where present, on cuda:0."""

import dataclasses

import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING
wp.init()

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


def pytest_generate_tests(metafunc):
    if "device" in metafunc.fixturenames:
        metafunc.parametrize("device", DEVICES)


@pytest.fixture
def cuda_device():
    if not wp.is_cuda_available():
        pytest.skip("no CUDA device here")
    return "cuda:0"


def small_scene(name="dam_break_2d", **changes):
    """A built-in scene with top-level fields replaced and ``physics``/``numerics``/``tank`` merged."""
    import mpswarp

    scene = mpswarp.resolve_scene(name)
    for section in ("physics", "numerics", "tank"):
        if section in changes:
            changes[section] = dataclasses.replace(getattr(scene, section), **changes[section])
    return dataclasses.replace(scene, **changes).validate()
