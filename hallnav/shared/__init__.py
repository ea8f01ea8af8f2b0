"""What both sides import: key space, messages, config, map format, the Zenoh session helper."""
