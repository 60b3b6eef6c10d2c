"""Benchmarks printing one JSON object each; run from the repository root as `python -m bench.NAME`.

Run as modules, not as `python bench/NAME.py`: a script's folder goes first on the import path, and
`bench/radnet.py` would then shadow the `radnet` package.
"""


def config_overrides(pairs: list[str]) -> dict:
    """A benchmark's `-- --section.key value` pairs as nested config data."""
    import configs

    if len(pairs) % 2:
        raise SystemExit(f"options after -- come in pairs, got {pairs}")
    items = [f"{flag.lstrip('-').replace('-', '_')}={value}" for flag, value in zip(pairs[::2], pairs[1::2])]
    return configs.parse_overrides(items)
