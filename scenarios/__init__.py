"""Bundled scenario maps (TOML), installed as ``habc_mission.scenarios``."""
