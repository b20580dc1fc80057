"""Declarative scene and experiment specifications (TOML) and their validating loader."""
