"""The study layer: declarative study files (TOML) -> ordered runs -> launchers."""
