"""lcewarp: light-driven liquid-crystal-elastomer microstructures on NVIDIA Warp.

Units everywhere: micrometres, seconds, MPa (forces uN, energies pJ); light intensity mW/cm^2.
"""

__version__ = "0.1.0"


def load_scene(source, overrides=None):
    """Load and validate a scene (TOML path or dict); see :mod:`lcewarp.scene`."""
    from lcewarp.scene import load_scene as _load

    return _load(source, overrides)


def run(scene, **kwargs):
    """Run a scene and return its :class:`lcewarp.runner.Result`; see :func:`lcewarp.runner.run`."""
    from lcewarp.runner import run as _run

    return _run(scene, **kwargs)
