"""Layered settings: defaults, then YAML files, then flags; checks that name where a bad value
came from (file and line, or flag, and key); YAML output; a markdown table of the options."""

from __future__ import annotations

import difflib
import functools
import types
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

from gpom.config.settings import MapConfig
from gpom.errors import GpomError, InputError
from gpom.utils.files import write_text

__all__ = ["Layer", "dump_config", "load_yaml", "options_table", "resolve", "to_dict", "validate"]

Layer = dict[str, tuple[Any, str]]
"""A layer of settings: dotted key -> (value, where it came from, for messages)."""


# -- types and values ------------------------------------------------------------------------------
class _Bad(Exception):
    """A value that does not fit its setting (message without the key)."""


_NONE_WORDS = ("null", "none", "~", "")
_TRUE_WORDS = ("true", "yes", "on", "1")
_FALSE_WORDS = ("false", "no", "off", "0")


def _describe(value: Any) -> str:
    return repr(value) if isinstance(value, str) else f"{value!r} ({type(value).__name__})"


def _number(value: Any, kind: type) -> Any:
    if isinstance(value, bool):
        raise _Bad(f"expected a number, got {_describe(value)}")
    if isinstance(value, str):
        try:
            value = float(value)  # YAML 1.1 reads 1e-3 as text
        except ValueError:
            raise _Bad(
                f"expected {'a number' if kind is float else 'an integer'}, got {value!r}"
            ) from None
    if kind is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int):
            raise _Bad(f"expected an integer, got {_describe(value)}")
        return value
    if not isinstance(value, int | float):
        raise _Bad(f"expected a number, got {_describe(value)}")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise _Bad(f"expected a finite number, got {value}")
    return value


def _coerce(value: Any, tp: Any) -> Any:
    """``value`` (from YAML, a flag's text, or Python) as type ``tp``, or :class:`_Bad`."""
    origin, args = get_origin(tp), get_args(tp)
    if origin in (Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        if value is None or (isinstance(value, str) and value.strip().lower() in _NONE_WORDS):
            return None
        return _coerce(value, inner[0])
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in _TRUE_WORDS + _FALSE_WORDS:
            return value.strip().lower() in _TRUE_WORDS
        raise _Bad(f"expected true or false, got {_describe(value)}")
    if tp in (int, float):
        return _number(value, tp)
    if tp is str:
        if isinstance(value, str):
            return value
        if isinstance(value, Path):
            return str(value)
        raise _Bad(f"expected text, got {_describe(value)}")
    if origin in (tuple, list):
        if isinstance(value, str):
            value = [v for v in value.replace(" ", "").split(",")]
        if not isinstance(value, list | tuple):
            raise _Bad(f"expected a list, got {_describe(value)}")
        item = args[0]
        if origin is tuple and args[-1] is not Ellipsis and len(args) != len(value):
            names = {2: "free,occupied", 4: "x0,y0,x1,y1"}.get(len(args), f"{len(args)} values")
            raise _Bad(f"expected {len(args)} numbers {names}, got {len(value)}: {list(value)}")
        out = [_coerce(v, item) for v in value]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise _Bad(f"expected a mapping, got {_describe(value)}")
        return dict(value)
    raise TypeError(f"unsupported setting type {tp}")  # pragma: no cover


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls)


def _fields(cls: type) -> dict[str, Any]:
    return {f.name: f for f in fields(cls)}


def _keys(cls: type, prefix: str = "") -> list[str]:
    """Every dotted key of ``cls`` (sections expanded)."""
    out = []
    hints = _hints(cls)
    for f in fields(cls):
        tp = hints[f.name]
        if is_dataclass(tp):
            out += _keys(tp, f"{prefix}{f.name}.")
        else:
            out.append(prefix + f.name)
    return out


def _unknown(key: str, cls: type, where: str) -> InputError:
    known = _keys(cls)
    close = difflib.get_close_matches(key, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return InputError(f"{where}: unknown key {key!r}{hint}")


def _set(config: Any, key: str, value: Any, where: str) -> None:
    """Set dotted ``key`` of ``config`` to ``value`` (coerced and checked)."""
    root = type(config)
    obj, parts = config, key.split(".")
    for depth, name in enumerate(parts):
        cls = type(obj)
        f = _fields(cls).get(name)
        if f is None:
            raise _unknown(key, root, where)
        tp = _hints(cls)[name]
        rest = parts[depth + 1 :]
        if is_dataclass(tp):
            if not rest:
                raise InputError(f"{where}: key {key!r} is a section: set its keys ({key}.KEY)")
            obj = getattr(obj, name)
            continue
        if get_origin(tp) is dict and rest:  # free-form options: reader.scan_topic
            getattr(obj, name)[".".join(rest)] = value
            return
        if rest:
            raise _unknown(key, root, where)
        try:
            value = _coerce(value, tp)
        except _Bad as exc:
            raise InputError(f"{where}: key {key!r}: {exc}") from None
        meta = f.metadata
        if meta.get("choices") and value not in meta["choices"]:
            raise InputError(
                f"{where}: key {key!r}: expected one of {', '.join(meta['choices'])}, got {value!r}"
            )
        problem = meta["check"](value) if meta.get("check") else None
        if problem:
            raise InputError(f"{where}: key {key!r}: {problem}, got {show_value(value)}")
        setattr(obj, name, value)
        return


def show_value(value: Any) -> str:
    """A setting's value as a flag or a message writes it (``true``, ``a,b``...)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple | list):
        return ",".join(str(v) for v in value)
    return str(value)


def _get(config: Any, key: str) -> Any:
    for part in key.split("."):
        config = getattr(config, part)
    return config


def validate(config: Any) -> Any:
    """Check every setting of ``config`` (a :class:`MapConfig` or :class:`QueryConfig` built in
    Python); values are coerced in place. Returns ``config``."""
    for key in _keys(type(config)):
        _set(config, key, _get(config, key), type(config).__name__)
    return config


# -- layering --------------------------------------------------------------------------------------
def resolve(cls: type, *layers: Layer) -> Any:
    """Defaults of ``cls``, then each layer in turn (later wins): the resolved settings.

    A layer maps dotted keys to ``(value, where)``; ``where`` (``"run.yaml:12"``,
    ``"--resolution"``) starts the message of any error about that key.
    """
    config = cls()
    for layer in layers:
        for key, (value, where) in layer.items():
            _set(config, key, value, where)
    return config


def load_yaml(path: str | Path, cls: type) -> Layer:
    """The settings in a YAML file, as a layer for :func:`resolve`.

    Keys may be nested (``model: {tile_size: 3}``) or dotted (``model.tile_size: 3``). Relative
    paths (``log``, ``out``) are taken from the file's folder. Unknown keys are rejected, naming
    the file and the line.
    """
    try:
        import yaml
    except ImportError:
        raise GpomError("configuration files need PyYAML: pip install pyyaml") from None
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the configuration ({exc.strerror})") from None
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        layer: Layer = {}
        if node is not None:
            if not isinstance(node, yaml.MappingNode):
                raise InputError(
                    f"{path}:{node.start_mark.line + 1}: expected a mapping of settings"
                )
            _walk(node, loader, cls, "", path, layer)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise InputError(f"{path}{line}: not valid YAML ({problem})") from None
    finally:
        loader.dispose()
    return layer


def _kind(root: type, dotted: str) -> str | None:
    """What a dotted key names: "section", "options" (a free-form mapping), "option" (a key in
    one), "leaf", or None (unknown)."""
    cls: Any = root
    parts = dotted.split(".")
    for depth, part in enumerate(parts):
        hints = _hints(cls)
        if part not in hints:
            return None
        tp, last = hints[part], depth == len(parts) - 1
        if is_dataclass(tp):
            if last:
                return "section"
            cls = tp
        elif get_origin(tp) is dict:
            return "options" if last else "option"
        else:
            return "leaf" if last else None
    return None  # pragma: no cover


def _walk(node, loader, root: type, prefix: str, path: Path, layer: Layer) -> None:
    import yaml

    for key_node, value_node in node.value:
        where = f"{path}:{key_node.start_mark.line + 1}"
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, str):
            raise InputError(f"{where}: keys must be text, got {key!r}")
        dotted = prefix + key
        kind = _kind(root, dotted)
        if kind is None:
            raise _unknown(dotted, root, where)
        if kind == "section":
            if not isinstance(value_node, yaml.MappingNode):
                raise InputError(f"{where}: key {dotted!r} is a section: expected a mapping")
            _walk(value_node, loader, root, dotted + ".", path, layer)
            continue
        if kind == "options" and isinstance(value_node, yaml.MappingNode):
            for k_node, v_node in value_node.value:
                k = loader.construct_object(k_node, deep=True)
                v = loader.construct_object(v_node, deep=True)
                layer[f"{dotted}.{k}"] = (v, f"{path}:{k_node.start_mark.line + 1}")
            continue
        if _meta(root, dotted).get("command_line"):
            flag = _meta(root, dotted).get("flag") or dotted
            raise InputError(
                f"{where}: key {dotted!r} is taken from the command line only ({flag}), "
                "not from a configuration file"
            )
        value = loader.construct_object(value_node, deep=True)
        if kind == "options" and value is not None:
            raise InputError(f"{where}: key {dotted!r}: expected a mapping, got {value!r}")
        if _meta(root, dotted).get("path") and isinstance(value, str) and value:
            if not Path(value).is_absolute():
                value = str((path.parent / value).resolve())
        layer[dotted] = (value, where)


def _meta(root: type, dotted: str) -> dict:
    cls: Any = root
    parts = dotted.split(".")
    for part in parts[:-1]:
        cls = _hints(cls).get(part)
        if not is_dataclass(cls):
            return {}
    f = _fields(cls).get(parts[-1])
    return dict(f.metadata) if f is not None else {}


# -- output ----------------------------------------------------------------------------------------
def to_dict(config: Any) -> dict[str, Any]:
    """Nested plain data (lists for tuples) of a settings dataclass."""
    out: dict[str, Any] = {}
    for f in fields(config):
        if f.metadata.get("command_line"):
            continue  # never written to a file (see settings.doc)
        value = getattr(config, f.name)
        if is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple | list):
            out[f.name] = list(value)
        elif isinstance(value, dict):
            out[f.name] = dict(value)
        else:
            out[f.name] = value
    return out


def dump_config(config: Any, path: str | Path, header: str | None = None) -> Path:
    """Write ``config`` as YAML to ``path`` (atomically), with ``header`` as a comment."""
    try:
        import yaml
    except ImportError:
        raise GpomError("writing the configuration needs PyYAML: pip install pyyaml") from None
    text = yaml.safe_dump(to_dict(config), sort_keys=False, default_flow_style=None)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + text
    return write_text(path, text)


def options_table(cls: type = MapConfig) -> str:
    """A markdown table of the settings of ``cls``: key, flag, default, meaning."""
    rows = ["| key | flag | default | meaning |", "|---|---|---|---|"]

    def walk(c: type, prefix: str) -> None:
        hints = _hints(c)
        instance = c()
        for f in fields(c):
            if is_dataclass(hints[f.name]):
                walk(hints[f.name], f"{prefix}{f.name}.")
                continue
            meta = f.metadata
            flag = meta.get("flag") or ""
            default = getattr(instance, f.name)
            shown = "null" if default is None else show_value(default) if default != {} else "{}"
            meaning = meta.get("help", "")
            if meta.get("choices"):
                meaning += f" ({' / '.join(meta['choices'])})"
            rows.append(
                f"| `{prefix}{f.name}` | {f'`{flag}`' if flag else ''} | `{shown}` | {meaning} |"
            )

    walk(cls, "")
    return "\n".join(rows)
