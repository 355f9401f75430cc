"""Shipped pipeline presets (TOML), read with ``mvtrack.config.preset_text``."""
