"""The `tacbench` command: thin wrappers over importable `run(cfg)` functions."""
