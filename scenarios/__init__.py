"""Scenario TOML files shipped as package data of ``plant_emulator``."""
