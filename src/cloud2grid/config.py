"""Method configuration: YAML config files, option overrides and a commented dump.

A config file is a flat YAML mapping of one method's parameters, optionally
with a ``method:`` key naming the method it is for — exactly what
``cloud2grid config dump --method M`` prints. Precedence: method defaults <
config file < explicit options.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from cloud2grid.errors import ConfigError
from cloud2grid.methods import Method, MethodParams, get_method

__all__ = ["dump_config", "load_config_file", "parse_option_args", "resolve_params"]


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Read a YAML config file into a dict (ConfigError naming the file on any problem)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("config file not found", p) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read config file: {exc}", p) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"invalid YAML: {exc}".replace("\n", " "), p) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"config must be a mapping of parameter names to values, got {type(data).__name__}", p
        )
    return {str(k): v for k, v in data.items()}


def _field_names(method: Method[Any]) -> list[str]:
    return list(method.params.model_fields)


def check_keys(method: Method[Any], values: Mapping[str, Any], source: str) -> None:
    """ConfigError for keys the method does not have, with close matches suggested."""
    known = _field_names(method)
    for key in values:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=2)
            hint = f" (did you mean {' or '.join(close)}?)" if close else ""
            raise ConfigError(
                f"{source}: method {method.name!r} has no parameter {key!r}{hint}; see `cloud2grid methods {method.name}`"
            )


def _parse_value(text: str) -> Any:
    """An option value as YAML would read it; comma lists become lists."""
    if "," in text and not text.strip().startswith("["):
        return [_parse_value(t) for t in text.split(",")]
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def parse_option_args(method: Method[Any], args: Sequence[str]) -> dict[str, Any]:
    """Turn extra CLI tokens (``--ground-z -1.9``, ``--x=1``, ``--flag``, ``--no-flag``) into values."""
    fields = method.params.model_fields
    out: dict[str, Any] = {}
    i = 0
    while i < len(args):
        tok = args[i]
        if not tok.startswith("--") or tok == "--":
            raise ConfigError(f"unexpected argument {tok!r}")
        name, eq, value = tok[2:].partition("=")
        key = name.replace("-", "_")
        negated = key.startswith("no_") and key[3:] in fields and fields[key[3:]].annotation is bool
        if negated:
            out[key[3:]] = False
            i += 1
            continue
        check_keys(method, {key: None}, f"option --{name}")
        if eq:
            out[key] = _parse_value(value)
            i += 1
        elif fields[key].annotation is bool and (i + 1 == len(args) or args[i + 1].startswith("--")):
            out[key] = True
            i += 1
        elif i + 1 < len(args):
            out[key] = _parse_value(args[i + 1])
            i += 2
        else:
            raise ConfigError(f"option --{name} needs a value")
    return out


def resolve_params(
    method_name: str | None,
    config_path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    option_args: Sequence[str] = (),
) -> tuple[Method[Any], MethodParams]:
    """The method and its validated parameters from defaults, a config file and explicit options.

    ``method_name`` wins over the config file's ``method:`` key; the default method is ``height``.
    """
    file_values = load_config_file(config_path) if config_path is not None else {}
    file_method = file_values.pop("method", None)
    if method_name is not None and file_method is not None and method_name != file_method:
        raise ConfigError(
            f"config file is for method {file_method!r} but --method {method_name!r} was given", config_path
        )
    method = get_method(method_name or file_method or "height")
    if config_path is not None:
        check_keys(method, file_values, str(config_path))
    values = {**file_values, **parse_option_args(method, option_args)}
    values.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return method, method.make_params(values)


def dump_config(method: Method[Any], params: MethodParams | None = None) -> str:
    """A commented YAML config of ``params`` (defaults when None) that ``--config`` reads back."""
    params = params if params is not None else method.params()
    lines = [f"# cloud2grid config for method {method.name!r}: {method.summary}", f"method: {method.name}"]
    data = params.model_dump(mode="json")
    for name, info in method.params.model_fields.items():
        if info.description:
            lines.append(f"# {info.description}")
        value = yaml.safe_dump({name: data[name]}, default_flow_style=True, sort_keys=False).strip()
        lines.append(value[1:-1] if value.startswith("{") else value)
    return "\n".join(lines) + "\n"
