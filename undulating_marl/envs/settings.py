"""Env settings given on a command line: ``--set key=value`` pairs and ``--env '{...}'`` JSON.

Both return a plain settings dict, which :class:`~undulating_marl.core.config.EnvConfig`
then validates (``from_settings``) wherever the dict is used.
"""

from __future__ import annotations

import json
from typing import Any

__all__ = ["parse_settings", "parse_json_settings"]


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_settings(pairs: list[str]) -> dict[str, Any]:
    """``["n_robots=5", "kind=mission"]`` -> ``{"n_robots": 5, "kind": "mission"}`` (values
    are read as JSON where they parse, else as strings)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects key=value, got {pair!r}")
        out[key.strip()] = _parse_value(value.strip())
    return out


def parse_json_settings(text: str, flag: str = "--env") -> dict[str, Any]:
    """Settings given as a JSON object on a command line (``--env '{"n_robots": 5}'``);
    ``ValueError`` naming ``flag`` when ``text`` is not a JSON object."""
    try:
        extra = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{flag} must be a JSON object, got {text!r}") from exc
    if not isinstance(extra, dict):
        raise ValueError(f"{flag} must be a JSON object, got {text!r}")
    return extra
