"""The single `evonerf` console script: one subcommand per job, options generated from configs.

Each command lives in its own module of this package with `COMMAND` (its words), `HELP`,
`SECTIONS` (the config sections it reads), `add_arguments(parser)` and `run(args, config)`, and
optionally `PRESET_LAYERS`: shipped presets laid over --preset for that command (training's recipe).
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import logging
import sys
import traceback
import typing
from pathlib import Path

import configs
from configs import InputError
from evonerf.config import Config

COMMANDS = (
    "evonerf.cli.scene",
    "evonerf.cli.nerf",
    "evonerf.cli.nerf_render",
    "evonerf.cli.train",
    "evonerf.cli.predict",
    "evonerf.cli.grasps",
    "evonerf.cli.dataset_generate",
    "evonerf.cli.dataset_show",
    "evonerf.cli.declutter",
    "evonerf.cli.serve",
)
"""Modules of the registered subcommands, in the order `--help` lists them."""


def _option_type(tp):
    """An argparse converter for a config field type: YAML for anything structured."""
    if tp in (int, float, str):
        return tp
    return configs.parse_value


def _lookup(data: dict, dotted: str):
    for part in dotted.split("."):
        data = data[part]
    return data


def add_config_options(
    parser: argparse.ArgumentParser,
    sections: tuple[str, ...],
    preset: dict | None = None,
    show_all: bool = False,
    preset_name: str = "cpu",
) -> None:
    """Add --preset, --config and one --section.field option per config field of `sections`, a group a section.

    Help shows each option's value in `preset` (the resolved plain data of the run's preset layers). Without
    `show_all` it lists only the options that preset sets away from the papers' defaults; all stay usable.
    """
    group = parser.add_argument_group("configuration")
    group.add_argument("--preset", default="cpu", help="config preset: cpu (default) or paper, or a YAML file")
    group.add_argument("--config", help="a YAML file (or a shipped preset such as rgbgrasp) laid over the preset")
    group.add_argument("--help-all", action="help", help="show every config option, grouped by section, and exit")
    hints = typing.get_type_hints(Config)
    rows = [("", row) for row in configs.leaf_fields(Config) if "." not in row[0]]  # seed, device
    for section in sections:
        rows += [(section, row) for row in configs.leaf_fields(hints[section], f"{section}.")]
    groups = {"": group}
    hidden = 0
    for section, (name, tp, default, doc) in rows:
        value = _lookup(preset, name) if preset is not None else configs.to_dict(default)
        shown = show_all or value != configs.to_dict(default)
        hidden += not shown
        if section not in groups:
            title = f"{section} (values of the {preset_name} preset)"
            groups[section] = parser.add_argument_group(title)
        help_text = f"{doc} [{preset_name}: {value!r}]".replace("%", "%%") if shown else argparse.SUPPRESS
        groups[section].add_argument(
            "--" + name.replace("_", "-"),
            dest=f"cfg:{name}",
            type=_option_type(tp),
            default=argparse.SUPPRESS,
            metavar=getattr(tp, "__name__", "VALUE").upper(),
            help=help_text,
        )
    if hidden:
        group.description = (
            f"{hidden} more options take the papers' defaults in the {preset_name} preset: --help-all lists them"
        )


def config_from_args(args: argparse.Namespace, layers: tuple[str, ...] = ()) -> Config:
    """The resolved config: defaults, --preset, the command's own preset `layers`, --config, then options."""
    data = configs.load_preset(args.preset)
    for layer in layers:
        data = configs.merge(data, configs.load_preset(layer))
    if args.config is not None:
        data = configs.merge(data, configs.load_preset(args.config))
    overrides: dict = {}
    for dest, value in vars(args).items():
        if dest.startswith("cfg:"):
            node = overrides
            *parents, leaf = dest[4:].split(".")
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
    return configs.from_dict(Config, configs.merge(data, overrides))


class _Parser(argparse.ArgumentParser):
    """argparse with a "did you mean" for unknown options, as config files get (`configs.from_dict`)."""

    def parse_args(self, args=None, namespace=None):
        parsed, unknown = self.parse_known_args(args, namespace)
        if unknown:
            known = getattr(parsed, "known_options", None) or [s for a in self._actions for s in a.option_strings]
            hints = []
            for word in unknown:
                close = difflib.get_close_matches(word.split("=")[0], known, n=1) if word.startswith("--") else []
                hints += [f"; did you mean {close[0]}?"] if close else []
            self.error(f"unrecognized arguments: {' '.join(unknown)}{''.join(hints)}")
        return parsed


def _preset_data(argv: list[str], layers: tuple[str, ...]) -> tuple[dict | None, str]:
    """The plain data that --preset and --config in `argv` resolve to (for help texts), and the preset's name."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="cpu")
    pre.add_argument("--config")
    known, _ = pre.parse_known_args(argv)
    try:
        data = configs.load_preset(known.preset)
        for layer in (*layers, *([known.config] if known.config else [])):
            data = configs.merge(data, configs.load_preset(layer))
        return configs.to_dict(configs.from_dict(Config, data)), str(known.preset)
    except (InputError, OSError):  # reported when the command runs; help falls back to the defaults
        return None, "default"


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The `evonerf` parser; `argv` (the command line) picks the preset whose values the help shows."""
    from evonerf import __version__

    argv = sys.argv[1:] if argv is None else argv
    show_all = "--help-all" in argv

    parser = _Parser(prog="evonerf", description="Grasp glassware from RGB: evolving NeRF + Rad-Net.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--version", action="version", version=f"evonerf {__version__}")
    tree = {(): parser.add_subparsers(title="commands", metavar="COMMAND", required=True)}
    for module_name in COMMANDS:
        module = importlib.import_module(module_name)
        *groups, leaf = module.COMMAND
        for depth in range(len(groups)):
            key = tuple(groups[: depth + 1])
            if key not in tree:
                group_parser = tree[key[:-1]].add_parser(key[-1], help=module.GROUP_HELP)
                tree[key] = group_parser.add_subparsers(title="commands", metavar="COMMAND", required=True)
        sub = tree[tuple(groups)].add_parser(leaf, help=module.HELP, description=module.HELP)
        module.add_arguments(sub)
        preset, name = _preset_data(argv, getattr(module, "PRESET_LAYERS", ())) if _asks_help(argv) else (None, "")
        add_config_options(sub, module.SECTIONS, preset, show_all, name or "default")
        sub.set_defaults(command=module, known_options=[s for a in sub._actions for s in a.option_strings])
    return parser


def _log_handler(args: argparse.Namespace) -> logging.FileHandler | None:
    """A handler keeping everything logged in `evonerf.log` in the command's --out folder (beside a file --out)."""
    out = getattr(args, "out", None)
    if out is None:
        return None
    out = Path(out)
    folder = out.parent if out.suffix else out
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(folder / "evonerf.log")
    except OSError:
        return None
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    return handler


def _asks_help(argv: list[str]) -> bool:
    return any(a in ("-h", "--help", "--help-all") for a in argv)


def main(argv: list[str] | None = None) -> int:
    """Run one command; every failure ends in one sentence on stderr and an exit code, never a traceback.

    2: bad input (the sentence says which and what to do); 130: interrupted (rerun the command to resume);
    1: an internal error (its traceback is in the log file).
    """
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    handler = _log_handler(args)
    if handler is not None:
        logging.getLogger().addHandler(handler)
    try:
        return _run(args, Path(handler.baseFilename) if handler else None)
    finally:
        if handler is not None:
            logging.getLogger().removeHandler(handler)
            handler.close()


def _run(args: argparse.Namespace, log_file: Path | None) -> int:
    try:
        config = config_from_args(args, getattr(args.command, "PRESET_LAYERS", ()))
        args.command.run(args, config)
    except (InputError, FileNotFoundError) as error:
        print(f"evonerf: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("evonerf: interrupted; what was finished is kept — rerun the same command to resume", file=sys.stderr)
        return 130
    except Exception as error:  # a bug, not the user's input: say so, and keep the traceback in the log
        if log_file is not None:
            with open(log_file, "a") as log:
                traceback.print_exc(file=log)
        if args.verbose:
            traceback.print_exc()
        where = f"; the traceback is in {log_file}" if log_file else "; rerun with -v for the traceback"
        print(f"evonerf: internal error ({type(error).__name__}: {error}){where}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
