"""lcewarp: light-driven liquid-crystal-elastomer microstructures on NVIDIA Warp.

Units everywhere: micrometres, seconds, MPa (forces uN, energies pJ); light intensity mW/cm^2.
"""

__version__ = "0.1.0"
