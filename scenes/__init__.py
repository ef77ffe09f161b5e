"""Built-in scene files (TOML data). ``envmatte scenes`` lists them."""
