"""Shared test fixtures: the device list (CPU always, CUDA when present) and small meshes."""

import numpy as np
import pytest

from lcewarp.device import init_warp

init_warp()

import warp as wp  # noqa: E402


def available_devices():
    devices = ["cpu"]
    if wp.get_cuda_device_count() > 0:
        devices.append("cuda:0")
    return devices


@pytest.fixture(params=available_devices())
def device(request):
    """Every test that takes ``device`` runs on the CPU and, where present, on CUDA."""
    return request.param


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
