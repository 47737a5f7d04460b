"""Moved to :mod:`gpff_opt.plant.machine_effects` (the simulator's effects belong to the plant);
this name stays for code written against it."""

from ..plant.machine_effects import *  # noqa: F401,F403
from ..plant.machine_effects import __all__  # noqa: F401
