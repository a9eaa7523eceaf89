"""Reading a spec: YAML (unique keys, bounded size and nodes) to a validated :class:`ExperimentSpec`,
every problem one line naming the file, the field, the value and what is allowed; input paths
made absolute once; the resolved spec written back as YAML."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml
from pydantic import (
    ValidationError,
)

from ..exceptions import SpecError
from ..files.io import read_input
from .base import format_validation_error
from .experiment import SPEC_SOURCE, ExperimentSpec


def spec_from_dict(data: Any, source: str = "<spec>") -> ExperimentSpec:
    """Validate a parsed YAML mapping; raise SpecError with a one-line message."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise SpecError(f"{source}: (top level): expected a mapping of keys, got {type(data).__name__}")
    token = SPEC_SOURCE.set(source)
    try:
        return ExperimentSpec.model_validate(data)
    except ValidationError as exc:
        raise SpecError(format_validation_error(source, exc)) from None
    finally:
        SPEC_SOURCE.reset(token)


MAX_YAML_NODES = 100_000  # a spec has hundreds; an alias bomb of 1 KB expands to billions


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML SafeLoader that refuses a key given twice in one mapping (instead of the last winning)
    and a document whose aliases expand to more than MAX_YAML_NODES nodes."""

    def construct_document(self, node):
        sizes: dict[int, int] = {}

        def expanded(n) -> int:  # nodes once every alias is copied out (shared nodes counted once each use)
            if id(n) in sizes:
                return sizes[id(n)]
            sizes[id(n)] = 1  # a node that contains itself counts once
            if isinstance(n, yaml.SequenceNode):
                total = 1 + sum(expanded(c) for c in n.value)
            elif isinstance(n, yaml.MappingNode):
                total = 1 + sum(expanded(k) + expanded(v) for k, v in n.value)
            else:
                total = 1
            sizes[id(n)] = min(total, 10 * MAX_YAML_NODES)
            return sizes[id(n)]

        if expanded(node) > MAX_YAML_NODES:
            raise yaml.constructor.ConstructorError(
                None, None, f"aliases expand to more than {MAX_YAML_NODES} values (an alias bomb?)",
                node.start_mark)
        return super().construct_document(node)

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, "a mapping key must be a plain value", key_node.start_mark) from None
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first on line {seen[key] + 1})",
                    key_node.start_mark)
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def parse_yaml(text: str, source: str) -> Any:
    """YAML text -> Python objects, with a one-line SpecError naming the line on any problem."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "?"
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise SpecError(f"{source}: {where}: {problem}") from None
    except (RecursionError, ValueError, OverflowError) as exc:
        raise SpecError(f"{source}: cannot read the YAML ({type(exc).__name__})") from None


MAX_SPEC_BYTES = 1_000_000


def read_spec_file(path: str | Path) -> ExperimentSpec:
    """Read and validate a YAML spec file (UTF-8 text, not empty, no key given twice)."""
    p = Path(path)
    raw = read_input(p, "spec", MAX_SPEC_BYTES, SpecError)  # a regular file, bounded
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError(f"{p}: not UTF-8 text (a binary file, or another encoding); specs are "
                        "UTF-8 YAML") from None
    if "\x00" in text:
        raise SpecError(f"{p}: holds NUL bytes (a binary file?); specs are UTF-8 YAML")
    data = parse_yaml(text, str(p))
    if data is None:
        raise SpecError(f"{p}: the spec is empty; give at least one key (see experiments/)")
    return spec_from_dict(resolve_input_paths(data, p.parent), str(p))


def source_name(source: Any) -> str:
    """What a spec's one-line errors name as its source: the file, ``<yaml text>``, ``<dict>``, or
    ``ExperimentSpec`` for one built in code (as :func:`load_spec` names them)."""
    if isinstance(source, ExperimentSpec):
        return SPEC_SOURCE.get()
    if isinstance(source, dict):
        return "<dict>"
    if isinstance(source, str) and "\n" in source:
        return "<yaml text>"
    return str(source)


def load_spec(source: str | Path | dict[str, Any] | ExperimentSpec, *,
              base_dir: str | Path | None = None) -> ExperimentSpec:
    """A validated spec from a YAML file (a ``Path``, or a ``str`` without a newline), YAML text
    (a ``str`` holding a newline), a dict, or an ExperimentSpec (returned as it is).

    Relative dataset and URDF paths are taken from the spec file's folder, or from ``base_dir``
    (default: the working directory) for text and dicts.
    """
    if isinstance(source, ExperimentSpec):
        return source
    if base_dir is not None and (not isinstance(base_dir, (str, Path)) or str(base_dir) == ""):
        shown = type(base_dir).__name__ if not isinstance(base_dir, (str, int, float)) else repr(base_dir)
        raise SpecError(f"base_dir: {shown}; allowed: a folder path, or None (the working directory)")
    if isinstance(source, dict):
        return spec_from_dict(resolve_input_paths(source, Path(base_dir or ".")), source_name(source))
    if isinstance(source, str) and "\n" in source:
        name = source_name(source)
        data = parse_yaml(source, name)
        if not isinstance(data, dict):
            raise SpecError(f"{name}: (top level): expected a mapping of keys")
        return spec_from_dict(resolve_input_paths(data, Path(base_dir or ".")), name)
    if isinstance(source, (str, Path)):
        return read_spec_file(source)
    raise SpecError(f"spec: got {type(source).__name__}; allowed: a path, YAML text, a dict or an "
                    "ExperimentSpec")


def resolve_input_paths(data: Any, base: Path) -> Any:
    """The mapping with its relative input paths (``dataset.train.path``, ``dataset.test.path``,
    ``robot.path``) made absolute from ``base``, the spec file's directory, once: the spec means the
    same files from any working directory (``output.dir`` stays relative to it, as ``--out``)."""
    if not isinstance(data, dict):
        return data
    out = dict(data)

    def fix(section: dict, key: str) -> dict:
        value = section.get(key)
        if isinstance(value, str) and value and not Path(value).is_absolute():
            return {**section, key: os.path.normpath(os.path.join(os.path.abspath(base), value))}
        return section

    if isinstance(out.get("robot"), dict):
        out["robot"] = fix(out["robot"], "path")
    if isinstance(out.get("dataset"), dict):
        ds = dict(out["dataset"])
        for split in ("train", "test"):
            if isinstance(ds.get(split), dict):
                ds[split] = fix(ds[split], "path")
        out["dataset"] = ds
    return out


def resolved_yaml(spec: ExperimentSpec) -> str:
    """The spec with every default filled in, as YAML (stable key order)."""
    return yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False, default_flow_style=None)


def spec_with(spec: ExperimentSpec, **top) -> ExperimentSpec:
    """``spec`` with top-level sections replaced (a dict is merged into a section, None drops it),
    validated again."""
    data = spec.model_dump(mode="json")
    for key, value in top.items():
        if value is None:
            data.pop(key, None)
        elif isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return load_spec(data)
