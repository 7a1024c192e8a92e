"""Physics of the soaring task: wind fields and the point-mass glider.

- :mod:`soarbench.physics.thermal`: toroidal thermal and still air (wind and Jacobian, box frame)
- :mod:`soarbench.physics.glider`: airframe data and the batched RK4 point-mass model
"""

from soarbench.physics.glider import (
    ACTION_COMMANDS,
    N_ACTIONS,
    Airframe,
    GliderModel,
    specific_energy_jpkg,
    wrap_heading,
)
from soarbench.physics.thermal import StillAir, ToroidalThermal

__all__ = [
    "ACTION_COMMANDS",
    "N_ACTIONS",
    "Airframe",
    "GliderModel",
    "StillAir",
    "ToroidalThermal",
    "specific_energy_jpkg",
    "wrap_heading",
]
