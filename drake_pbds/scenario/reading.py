"""Read a scenario file, once, with Drake's ``yaml_load_typed`` into the
dataclasses of :mod:`drake_pbds.scenario.config`, then check it
(:func:`drake_pbds.scenario.validation.validate`).

Drake's loader is the only judge of the file's types. Its messages name a
field but not where it sits (``could not convert string to float: 'big'``,
``The fields ['stifness'] were unknown to the schema``), so a failed load is
translated here into one line ``<file>: <key path>: <what is wrong>``: the
key path is read off the loader's own recursion (its frames in the
exception's traceback: each merges one key, or one item of a list, into its
parent), and the fault is said in the file's terms (the expected keys, the
expected tags, a tag or key that was renamed). The frame locals used are
those of pydrake 1.58's ``pydrake/common/yaml.py``; if they change, the
message still names the file and Drake's own words.
"""

from __future__ import annotations

import typing
from pathlib import Path

from pydrake.common.yaml import yaml_load_typed

from drake_pbds.scenario.config import RENAMED_KEYS, ScenarioConfig
from drake_pbds.scenario.errors import ConfigError
from drake_pbds.scenario.tree_schema import RENAMED_TAGS

_MERGE_ITEM = "_merge_yaml_dict_item_into_target"  # merges one key (or list item)
_MERGE_DICT = "_merge_yaml_dict_into_target"       # merges a mapping into a dataclass
_KINDS = {float: "a number", int: "a whole number", bool: "true or false", str: "a string"}


def read(path) -> ScenarioConfig:
    """The scenario file at ``path``, read and its values checked;
    ConfigError (one line naming the file and the key) if it cannot be."""
    from drake_pbds.scenario.validation import validate

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    try:
        path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
    config = load_typed(ScenarioConfig, str(path))
    validate(config, str(path))
    return config


def load_typed(schema, file: str):
    """``yaml_load_typed(schema, file)`` with its errors as ConfigErrors."""
    try:
        return yaml_load_typed(schema=schema, filename=file)
    except Exception as err:  # noqa: BLE001 (every failure of the loader is the file's)
        # one line, whatever the loader said (the YAML parser's own messages have several)
        raise ConfigError(f"{file}: {' '.join(drake_error(err).split())}") from None


def drake_error(err: Exception) -> str:
    """``<key path>: <what is wrong>`` for an error of Drake's loader."""
    frames = _loader_frames(err.__traceback__)
    if not frames:  # the YAML parser's own, or a document that is no mapping
        if "YAML root" in str(err):
            return "the top level must be a mapping of keys"
        mark = getattr(err, "problem_mark", None)  # the YAML parser's errors point into the file
        if mark is not None:
            return f"line {mark.line + 1}, column {mark.column + 1}: not valid YAML: " \
                   f"{getattr(err, 'problem', None) or err}"
        return f"not valid YAML: {err}"
    path = _key_path(frames)
    inner = frames[-1]
    if inner.f_code.co_name == _MERGE_DICT:
        return _mapping_error(err, inner.f_locals, path, frames)
    return f"{path or '(top level)'}: {_value_error(err, inner.f_locals, path)}"


def _loader_frames(tb) -> list:
    frames = []
    while tb is not None:
        if tb.tb_frame.f_code.co_name in (_MERGE_ITEM, _MERGE_DICT):
            frames.append(tb.tb_frame)
        tb = tb.tb_next
    return frames


def _key_path(frames) -> str:
    """The key path the loader was in: one step per key it merged (a
    repeated step, the same key's Optional or Union refined, counts once)."""
    path, seen = "", None
    items = [f for f in frames if f.f_code.co_name == _MERGE_ITEM]
    for i, frame in enumerate(items):
        name, target = frame.f_locals["name"], frame.f_locals["target"]
        if (name, id(target)) == seen:
            continue
        seen = (name, id(target))
        if name == "_" and i and isinstance(items[i - 1].f_locals.get("new_value"), list):
            path += f"[{len(items[i - 1].f_locals['new_value'])}]"  # the list item merged
        else:
            path = f"{path}.{name}" if path else str(name)
    return path


def _mapping_error(err, local: dict, path: str, frames) -> str:
    """A mapping that does not fit its dataclass: an unknown key, or no mapping."""
    unknown = local.get("extra_yaml_names")
    if isinstance(err, AssertionError) or not unknown:
        return f"{path or '(top level)'}: expected a mapping, got {local.get('yaml_dict')!r}"
    key = f"{path}.{unknown[0]}" if path else str(unknown[0])
    if key in RENAMED_KEYS:
        return f"{key}: renamed to {RENAMED_KEYS[key]}"
    untagged = _untagged_choice(frames)
    return (f"{key}: unknown key (expected one of {', '.join(local['schema_names'])})"
            + (f"; no tag, so read as !{untagged}" if untagged else ""))


def _untagged_choice(frames) -> str | None:
    """The class a tagged choice (a Union) fell back to when its mapping had
    no tag: Drake's loader reads it as the first option."""
    items = [f for f in frames if f.f_code.co_name == _MERGE_ITEM]
    if not items:
        return None
    local = items[-1].f_locals
    value, options = local.get("yaml_value"), typing.get_args(local.get("value_schema"))
    if len(items) >= 2 and isinstance(value, dict) and "_tag" not in value:
        outer = typing.get_args(items[-2].f_locals.get("value_schema"))
        if len([o for o in outer if o is not type(None)]) > 1 and not options:
            return local["value_schema"].__name__
    return None


def _value_error(err, local: dict, path: str) -> str:
    schema, value = local.get("value_schema"), local.get("yaml_value")
    options = [o for o in typing.get_args(schema) if o is not type(None)]
    if "type tag" in str(err):
        tag = value.get("_tag", "").removeprefix("!") if isinstance(value, dict) else ""
        if tag in RENAMED_TAGS:
            return f"!{tag}: renamed to !{RENAMED_TAGS[tag]}"
        last = path.rsplit(".", 1)[-1]
        what = "task" if last.startswith("tasks[") else last  # map, manifold, path, ...
        return (f"unknown {what} (!{tag}); expected one of "
                f"{', '.join('!' + o.__name__ for o in options)}")
    if schema in _KINDS:
        return f"expected {_KINDS[schema]}, got {value!r}"
    if typing.get_origin(schema) is list or schema is list:
        return f"expected a list, got {value!r}"
    if typing.get_origin(schema) is dict:
        return f"expected a mapping, got {value!r}"
    if options and not isinstance(value, dict):
        return (f"expected a mapping (with a tag: one of "
                f"{', '.join('!' + o.__name__ for o in options)}), got {value!r}")
    return f"{err}"
