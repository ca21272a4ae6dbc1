"""auv_dive_sim: REMUS 100 plant with surface waves, sensors, the simulator and recorder nodes, the in-process runner, launcher and the auv-dive CLI."""
from .campaign import sweep  # noqa: F401  (light: heavy imports happen inside the call)
