"""``python -m rclip_policy.cli``."""

from rclip_policy.cli import main

main()
