"""Read ROS 2 params files (``node: ros__parameters: {...}``) without ROS.

The same files are passed to nodes with ``--params-file``; the in-process runner reads
them here, so both modes get identical parameters. Matching follows rcl's rules for the
keys used in config/: ``/**`` (every node), ``/**/name`` and ``name`` (a node of that
name in any namespace), ``/ns/name`` (exact). Later, more specific keys override.
Nested dicts are flattened with '.' like ROS parameter names (``gp.window``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _specificity(key: str, node: str, namespace: str) -> int | None:
    fq = f"{namespace.rstrip('/')}/{node}" if namespace not in ("", "/") else f"/{node}"
    if key in ("/**", "**"):
        return 0
    if key in (f"/**/{node}", node):
        return 1
    if key == fq:
        return 2
    return None


def node_parameters(path: str | Path, node: str, namespace: str = "/") -> dict[str, Any]:
    """Flattened parameters a node ``namespace/node`` gets from the params file ``path``."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a params file maps node names to {{ros__parameters: ...}}")
    matches = []
    for key, body in data.items():
        spec = _specificity(str(key), node, namespace)
        if spec is None:
            continue
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ValueError(f"{path}: entry {key!r} has no 'ros__parameters' mapping")
        matches.append((spec, body["ros__parameters"] or {}))
    params: dict[str, Any] = {}
    for _, p in sorted(matches, key=lambda m: m[0]):
        params.update(_flatten(p))
    return params


class _Quoted(str):
    """A string value, written quoted."""


class _ParamsDumper(yaml.SafeDumper):
    """String values always quoted: rcl's params parser types an unquoted scalar by its
    text, so a run id such as ``19533129947011e1`` (hex digits) was read as a double and
    the node refused it; PyYAML quotes only what looks like a number to YAML 1.1."""


_ParamsDumper.add_representer(
    _Quoted, lambda dumper, v: dumper.represent_scalar("tag:yaml.org,2002:str", v, style="'")
)


def _quote_strings(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _quote_strings(x) for k, x in v.items()}  # keys stay plain
    if isinstance(v, (list, tuple)):
        return [_quote_strings(x) for x in v]
    return _Quoted(v) if isinstance(v, str) else v


def dump_params(sections: dict[str, Any]) -> str:
    """The YAML text of a ROS 2 params file (``{node: {"ros__parameters": ...}}``), every
    string value quoted (see :class:`_ParamsDumper`), keys sorted, block style."""
    return yaml.dump(
        _quote_strings(sections), Dumper=_ParamsDumper, default_flow_style=False, sort_keys=True
    )


def write_params_file(path: str | Path, node_key: str, params: dict[str, Any]) -> None:
    """Write flat ``params`` for ``node_key`` as a ROS 2 params file (for spawned nodes)."""
    Path(path).write_text(dump_params({node_key: {"ros__parameters": dict(params)}}))
