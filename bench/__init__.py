"""Benchmarks printing one JSON object each; run from the repository root as `python -m bench.NAME`.

Run as modules, not as `python bench/NAME.py`: a script's folder goes first on the import path, and
`bench/radnet.py` would then shadow the `radnet` package.
"""
