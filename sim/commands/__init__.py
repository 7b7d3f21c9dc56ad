"""CLI subcommands, one module each; :data:`COMMANDS` is the order shown in ``--help``."""

from leadfollow.sim.commands import bench, figure, gain, plan, scenario, simulate, sweep, view

__all__ = ["COMMANDS"]

COMMANDS = [scenario, plan, gain, simulate, sweep, figure, bench, view]
