"""The workflow configuration: schema validation with one-line errors, and the clip tables.

The schema (``workflow/schemas/config.schema.yaml``) is the single description of every key.
:func:`check_config` reports the first problem as ``<config file>: key 'a.b.c': <reason>``;
the Snakefile then calls ``snakemake.utils.validate`` to fill in the defaults.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import jsonschema
import yaml

from .errors import UserError
from .timecode import parse_time

#: config section -> clip kind (the folder under results/clips/)
CLIP_SECTIONS = {"clean_clips": "clean", "snow_clips": "snow", "eval_sequences": "eval"}
VIDEO_SUFFIXES = (".mkv", ".mp4", ".mov", ".avi", ".m4v", ".webm", ".ts", ".mts")


@dataclass(frozen=True)
class Clip:
    """One configured clip: its kind (clean | snow | eval), id, recording and exact times."""

    kind: str
    id: str
    recording: str
    path: str
    fps: float | None
    start: Fraction
    end: Fraction
    patches: object = None

    @property
    def stem(self) -> str:
        """Output path stem under results/, e.g. ``results/clips/clean/survey_a``."""
        return f"results/clips/{self.kind}/{self.id}"


def load_yaml(path: str | Path) -> dict:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise UserError(path, "does not exist") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark else path
        raise UserError(where, f"is not valid YAML ({getattr(err, 'problem', err)})") from None
    if not isinstance(data, dict):
        raise UserError(path, "must be a mapping of keys to values")
    return data


def _key(path) -> str:
    return ".".join(str(p) for p in path) or "(top level)"


def _reason(err: jsonschema.ValidationError) -> str:
    v = err.validator
    if v == "additionalProperties":
        extra = sorted(set(err.instance) - set(err.schema.get("properties", {})))
        return f"unknown key(s) {', '.join(map(repr, extra))} (allowed: {', '.join(err.schema.get('properties', {}))})"
    if v == "required":
        return err.message.replace(" is a required property", " is required")
    if v == "oneOf" and err.schema.get("description"):
        return f"{err.instance!r} is not valid: expected {err.schema['description']}"
    if v == "propertyNames":
        return f"{err.instance!r} is not a valid id (letters, digits, _ . -; must not start with a symbol)"
    if v == "pattern":
        return f"{err.instance!r} has the wrong form"
    return err.message


def check_config(config: dict, schema_path: str | Path, source: str = "config") -> None:
    """Raise :class:`UserError` ``<source>: key 'x.y': <reason>`` for the first problem found.

    Checks the JSON schema first, then what a schema cannot say: clips name recordings that
    exist, times parse and ``start < end``, frame folders have an fps.
    """
    schema = yaml.safe_load(Path(schema_path).read_text())
    validator = jsonschema.Draft202012Validator(schema)
    err = jsonschema.exceptions.best_match(validator.iter_errors(config))
    if err is not None:
        # For oneOf/anyOf the deepest context error is usually the useful one.
        path = list(err.absolute_path)
        if err.validator == "propertyNames":
            path = path + [err.instance]
        raise UserError(source, f"key '{_key(path)}': {_reason(err)}")
    recordings = config.get("recordings", {})
    for rid, rec in recordings.items():
        p = Path(rec["path"])
        if p.suffix.lower() not in VIDEO_SUFFIXES and "fps" not in rec and (p.is_dir() or not p.suffix):
            raise UserError(source, f"key 'recordings.{rid}': a folder of frames needs 'fps'")
    for section in CLIP_SECTIONS:
        for cid, clip in (config.get(section) or {}).items():
            key = f"{section}.{cid}"
            if clip["recording"] not in recordings:
                raise UserError(source, f"key '{key}.recording': unknown recording {clip['recording']!r} "
                                        f"(known: {', '.join(recordings) or 'none'})")
            try:
                start, end = parse_time(clip["start"]), parse_time(clip["end"])
            except ValueError as e:
                raise UserError(source, f"key '{key}': {e}") from None
            if start >= end:
                raise UserError(source, f"key '{key}': start {clip['start']} is not before end {clip['end']}")


def clips(config: dict) -> list[Clip]:
    """Every configured clip, in config order (clean, snow, eval)."""
    out = []
    for section, kind in CLIP_SECTIONS.items():
        for cid, c in (config.get(section) or {}).items():
            rec = config["recordings"][c["recording"]]
            out.append(Clip(kind, cid, c["recording"], rec["path"], rec.get("fps"),
                            parse_time(c["start"]), parse_time(c["end"]), c.get("patches")))
    return out


def config_hash(config: dict) -> str:
    """sha256 of the config as canonical JSON: the same settings give the same hash."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()
