"""Scene files shipped with mpswarp (TOML)."""
