"""Configuration: the one schema (every value with its unit, limits and help) and the scenes
built from it (TOML files and their assembly into the instrument and its engine)."""
