"""CLI subcommands, one module each; :data:`COMMANDS` is the order shown in ``--help``."""

from sim.commands import figure, gain, plan, scenario

__all__ = ["COMMANDS"]

COMMANDS = [scenario, plan, gain, figure]
