"""``rclip-bench``, the command line: each command is a thin shell over an importable function, tested
in-process (``tests/test_cli.py``).

Modules: ``base`` (the typer app and shared helpers), ``data`` (tasks, demos), ``encoders`` (encoders, encoders
build), ``kitchen`` (kitchen, evaluate), ``sweep``, ``tables`` (table, power, compare, reward), ``plan``,
``shifts``, ``actiondata``. ``kitchen``'s options are generated from ``KitchenRunConfig``'s field settings (``pipeline.config.settings``), so the CLI cannot
drift from the config. Argument checks that need no torch run first, so a typo is refused in about a second.
"""

from rclip_policy.cli.base import app
from rclip_policy.cli import data, encoders, gates, kitchen, plan, shifts, sweep, tables  # noqa: F401 - each registers its commands
from rclip_policy.cli import actiondata  # noqa: F401 - `rclip-bench actiondata` (Robotic-CLIP at scale)
from rclip_policy.cli.kitchen import KITCHEN_DERIVED, config_options, kitchen_config

__all__ = ["app", "main", "KITCHEN_DERIVED", "config_options", "kitchen_config"]


def main() -> None:
    app()
