"""Typed configs: dataclasses in the modules they configure, YAML presets in this folder.

This package holds the machinery every command shares: strict loading from plain data (an unknown
key or a wrong type is a `ConfigError` naming the key), presets, ``key=value`` overrides, help text
drawn from the docstring under each field, and saving a resolved config as plain YAML.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import inspect
import os
import tempfile
import textwrap
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import yaml

__all__ = [
    "ConfigError",
    "InputError",
    "field_docs",
    "from_dict",
    "to_dict",
    "merge",
    "load_preset",
    "parse_overrides",
    "resolve",
    "save_yaml",
    "atomic_write",
    "leaf_fields",
    "PRESETS",
    "parse_value",
    "lazy_exports",
]

T = TypeVar("T")

PRESETS = ("cpu", "paper")
"""Presets shipped in this folder; `cpu` is the default everywhere (DESIGN.md, Presets)."""


class InputError(ValueError):
    """Bad input a user can fix (a missing file, a broken mesh, a wrong shape); the CLI prints it."""


class ConfigError(InputError):
    """A config that cannot be used: unknown key, wrong type, missing preset."""


def field_docs(cls: type) -> dict[str, str]:
    """The docstring line written under each field of a dataclass, by field name."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0].body
        for node, nxt in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Check `value` against the annotation `tp`, converting only where lossless."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, key)
            except ConfigError as error:
                errors.append(str(error))
        raise ConfigError(f"{key}: {value!r} is not a {_type_name(tp)}")
    if origin is typing.Literal:
        if value not in args:
            choices = ", ".join(repr(a) for a in args)
            raise ConfigError(f"{key}: {value!r} is not one of {choices}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
            return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        items = [_coerce(v, item, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping of {tp.__name__} fields, got {value!r}")
        return from_dict(tp, value, prefix=f"{key}.")
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, (str, Path)):
            raise ConfigError(f"{key}: expected a path, got {value!r}")
        return Path(value)
    raise ConfigError(f"{key}: unsupported config type {_type_name(tp)}")


def from_dict(cls: type[T], data: dict[str, Any], prefix: str = "") -> T:
    """Build dataclass `cls` from plain data; unknown keys and wrong types are errors."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in data if k not in names]
    if unknown:
        key = unknown[0]
        close = difflib.get_close_matches(str(key), names, n=1)
        hint = f"; did you mean '{prefix}{close[0]}'?" if close else ""
        raise ConfigError(f"unknown config key '{prefix}{key}'{hint}")
    values = {k: _coerce(v, hints[k], f"{prefix}{k}") for k, v in data.items()}
    base = cls()
    for name in names:
        if name not in values:
            continue
        if dataclasses.is_dataclass(hints[name]) and isinstance(data[name], dict):
            # Nested sections merge into the defaults rather than replacing them.
            current = to_dict(getattr(base, name))
            values[name] = from_dict(hints[name], merge(current, data[name]), f"{prefix}{name}.")
    return dataclasses.replace(base, **values)


def to_dict(config: Any) -> Any:
    """Plain data (dicts, lists, numbers, strings) for a config, safe to dump as YAML."""
    if dataclasses.is_dataclass(config):
        return {f.name: to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, (list, tuple)):
        return [to_dict(v) for v in config]
    if isinstance(config, Path):
        return str(config)
    return config


def merge(base: dict, update: dict) -> dict:
    """A new dict: `update` laid over `base`, recursively for nested mappings."""
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def load_preset(name_or_path: str | Path) -> dict[str, Any]:
    """Plain data of a shipped preset (`cpu`, `paper`, ...) or of a YAML file."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise ConfigError(f"config file {path} does not exist")
        text = path.read_text()
    else:
        shipped = resources.files(__name__) / f"{name_or_path}.yaml"
        if not shipped.is_file():
            names = sorted(p.name[:-5] for p in resources.files(__name__).iterdir() if p.name.endswith(".yaml"))
            raise ConfigError(f"unknown preset '{name_or_path}'; shipped presets: {', '.join(names)}")
        text = shipped.read_text()
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as error:
        raise ConfigError(f"{name_or_path}: not valid YAML ({error})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{name_or_path}: a config file must be a mapping of sections")
    return data


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """Nested plain data from ``section.key=value`` strings (values parsed as YAML)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"override '{item}' is not of the form section.key=value")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            value = raw
        node = out
        *parents, leaf = key.strip().split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def resolve(cls: type[T], preset: str | Path = "cpu", overrides: dict | None = None) -> T:
    """`cls` defaults, then the preset, then the overrides: the resolved config of a run."""
    data = merge(load_preset(preset), overrides or {})
    return from_dict(cls, data)


def atomic_write(path: str | Path, data: str | bytes, durable: bool = False) -> Path:
    """Write a file so that a killed job leaves either the old file or the new one, never half.

    `durable` also flushes it to the disk before returning (what a service acknowledges must survive a crash).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb" if isinstance(data, bytes) else "w") as f:
            f.write(data)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
        if durable:
            folder = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(folder)
            finally:
                os.close(folder)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_yaml(config: Any, path: str | Path) -> Path:
    """Write a config as plain YAML, atomically."""
    return atomic_write(path, yaml.safe_dump(to_dict(config), sort_keys=False))


def leaf_fields(cls: type, prefix: str = "") -> list[tuple[str, Any, Any, str]]:
    """(dotted name, type, default, doc) for every non-dataclass field, nested sections flattened."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    base = cls()
    rows = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows += leaf_fields(tp, f"{prefix}{f.name}.")
        else:
            rows.append((f"{prefix}{f.name}", tp, getattr(base, f.name), docs.get(f.name, "")))
    return rows


def parse_value(text: str) -> Any:
    """A command-line value parsed as YAML (`[1, 2]`, `true`, `0.5`), else kept as a string."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def lazy_exports(package: str, sources: dict[str, str], namespace: dict[str, Any]):
    """PEP 562 `__getattr__` and `__dir__` for a package whose public names load on first use.

    Args:
        package: the package's `__name__`, for error messages.
        sources: public name -> module that defines it.
        namespace: the package's `globals()`; a loaded name is cached there.
    """
    import importlib

    def __getattr__(name: str) -> Any:
        if name not in sources:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(sources[name]), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(sources)

    return __getattr__, __dir__
