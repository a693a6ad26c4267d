"""Reading parameter files: YAML mappings and typed dataclass fields, with errors naming the
file (or the call) and the offending key."""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from dataclasses import asdict, fields
from pathlib import Path

from .errors import InputError


def read_yaml_mapping(path: str | os.PathLike, what: str) -> dict:
    """The mapping stored in a YAML file (an empty file is ``{}``).

    Raises:
        InputError: the file is missing or unreadable, not YAML, or not a mapping of ``what``.
    """
    import yaml

    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise InputError(f"{p}: cannot read {what} ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{p}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise InputError(f"{p}: {what} must be a mapping, got {type(data).__name__}")
    return dict(data)


def parameter_source(source, cls, what: str, presets: Mapping | None = None) -> tuple[dict, str]:
    """``(values, where)`` of a parameter source: an instance of the dataclass ``cls``, a name in
    ``presets``, a mapping, or a YAML file path; ``where`` names it in later errors.

    Raises:
        InputError: a path that is no file (nor a preset name).
    """
    if isinstance(source, cls):
        return asdict(source), "params"
    if presets is not None and isinstance(source, str) and source in presets:
        return dict(presets[source]), f"preset {source!r}"
    if isinstance(source, Mapping):
        return dict(source), "params"
    if not Path(source).is_file():
        hint = f" (or preset; presets: {sorted(presets)})" if presets is not None else ""
        raise InputError(f"{source}: no such {what} parameter file{hint}")
    return read_yaml_mapping(source, f"{what} parameters"), str(source)


def typed_fields(cls, values, where: str, what: str, kinds: Mapping | None = None, nullable=()) -> dict:
    """Check ``values`` against the fields of the dataclass ``cls`` (defaults constructible).

    Each value must have the type of the field's default (``kinds`` overrides it: a type or a
    tuple of types); ints are accepted for floats, tuples for lists, ``None`` for ``nullable``
    keys; bools only for bool fields.

    Returns:
        the values, converted, ready for ``cls(**values)``.
    Raises:
        InputError: ``values`` is not a mapping, or has unknown keys or mistyped values.
    """
    if not isinstance(values, Mapping):
        raise InputError(f"{where}: {what} parameters must be a mapping, got {type(values).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InputError(f"{where}: unknown {what} parameters {unknown}; known: {sorted(known)}")
    defaults = cls()
    out = {}
    for key, value in values.items():
        kind = (kinds or {}).get(key, type(getattr(defaults, key)))
        if value is None and key in nullable:
            out[key] = None
            continue
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if kind is list and isinstance(value, tuple):
            value = list(value)
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
            name = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
            raise InputError(f"{where}: {what} parameter {key} must be {name}, got {value!r}")
        out[key] = value
    return out


def load_dataclass(cls, source, overrides, what: str, presets: Mapping | None = None, kinds: Mapping | None = None,
                   nullable=()):
    """An instance of the parameter dataclass ``cls`` from ``source`` (``None``: the defaults; a
    preset name, a mapping, an instance or a YAML path, see :func:`parameter_source`), then
    ``overrides``; keys and types checked by :func:`typed_fields`, values by ``cls`` itself."""
    base, where = ({}, "defaults") if source is None else parameter_source(source, cls, what, presets)
    return cls(**typed_fields(cls, {**base, **dict(overrides or {})}, where, what, kinds, nullable))


def check_choices(params, choices: Mapping, what: str) -> None:
    """Raise :class:`InputError` unless every field ``name`` of ``params`` is in ``choices[name]``."""
    for name, allowed in choices.items():
        if getattr(params, name) not in allowed:
            raise InputError(f"{what} parameter {name} must be one of {allowed}, got {getattr(params, name)!r}")


def check_positive(params, names, what: str) -> None:
    """Raise :class:`InputError` unless every field in ``names`` of ``params`` is ``> 0``."""
    for name in names:
        if not getattr(params, name) > 0:
            raise InputError(f"{what} parameter {name} must be > 0, got {getattr(params, name)}")


#: Exponent notation that YAML 1.1 reads as a string (it wants a dot and a signed exponent: ``1e-5``, ``1.0e5``).
_EXPONENT_FLOAT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)[eE][+-]?\d+")


def parse_assignment(text: str) -> tuple[str, object]:
    """``"key=value"`` (a ``--set`` option) -> ``(key, value)``, the value parsed as a YAML
    scalar; numbers YAML 1.1 reads as strings (``1e-5``, ``2E3``) are read as floats."""
    import yaml

    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise InputError(f"--set expects key=value, got {text!r}")
    value = yaml.safe_load(raw)
    if isinstance(value, str) and _EXPONENT_FLOAT.fullmatch(value.strip()):
        value = float(value)
    return key.strip(), value
