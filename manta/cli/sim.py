"""``manta sim``: serve the simulated BlueROV2 Heavy + Alpha 5 as ArduSub would
(``sim_bridge.cli``, the simulator's own entry point)."""

from __future__ import annotations

from sim_bridge.cli import add_arguments, register, run

__all__ = ["add_arguments", "register", "run"]
